"""Reactive synthesis from scLTL with environment inputs: games, Mealy and Moore machines."""
