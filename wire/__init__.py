"""The wire: message types, their codec, key expressions and the Zenoh session factory."""
