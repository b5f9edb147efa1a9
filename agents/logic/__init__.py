"""scLTL: syntax, parser, DFA of good prefixes, LTL3 monitor, distributed alphabets (pure)."""
