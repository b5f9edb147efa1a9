"""The pymunk world, maps, doors, noisy sensors and the lockstep clock."""

# The folder installs as tlswarm.sim (pyproject's package-dir); run from the project's root, the
# bare name would import a second copy of every module, so it is refused.
if __name__ != "tlswarm.sim":
    raise ImportError(f"import tlswarm.sim, not {__name__}: the project's namespace is tlswarm")
