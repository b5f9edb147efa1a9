"""MCAP recorder, reader, replay and export."""
