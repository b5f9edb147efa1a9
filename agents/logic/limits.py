"""Limits on formula texts shared by the scLTL and CSL parsers (README "Limits")."""

from __future__ import annotations

#: The longest formula text either parser reads: a task is a line, not data, and this bounds
#: the parser's time (~1 s) before any translation starts. Kept apart from both parsers so
#: that a CSL query imports no LTL parser at start-up.
MAX_FORMULA_CHARS = 100_000
