"""The bottom layer: error base, grid geometry and moves, the scenario model (stdlib, numpy)."""

# The folder installs as tlswarm.core (pyproject's package-dir); run from the project's root, the
# bare name would import a second copy of every module, so it is refused.
if __name__ != "tlswarm.core":
    raise ImportError(f"import tlswarm.core, not {__name__}: the project's namespace is tlswarm")
