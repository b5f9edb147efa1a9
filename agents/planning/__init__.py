"""Transition systems, product automata, shortest satisfying paths, frontiers (pure, no I/O)."""
