"""tlswarm: a distributed multi-robot runtime for temporal-logic missions over Eclipse Zenoh."""

__version__ = "0.1.0"
