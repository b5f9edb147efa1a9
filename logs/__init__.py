"""MCAP recorder, reader, replay and export."""

# The folder installs as tlswarm.logs (pyproject's package-dir); run from the project's root, the
# bare name would import a second copy of every module, so it is refused.
if __name__ != "tlswarm.logs":
    raise ImportError(f"import tlswarm.logs, not {__name__}: the project's namespace is tlswarm")
