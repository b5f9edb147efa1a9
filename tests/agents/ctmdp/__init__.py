"""Test-only CTMDP helpers."""
