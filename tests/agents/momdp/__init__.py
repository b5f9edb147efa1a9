"""Test-only MOMDP helpers and oracles."""
