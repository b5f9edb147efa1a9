"""The wire: message types, their codec, key expressions and the Zenoh session factory."""

# The folder installs as tlswarm.wire (pyproject's package-dir); run from the project's root, the
# bare name would import a second copy of every module, so it is refused.
if __name__ != "tlswarm.wire":
    raise ImportError(f"import tlswarm.wire, not {__name__}: the project's namespace is tlswarm")
