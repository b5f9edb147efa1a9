"""A robot of the swarm: its pure planning core (logic, planning) and its process."""

# The folder installs as tlswarm.agents (pyproject's package-dir); run from the project's root, the
# bare name would import a second copy of every module, so it is refused.
if __name__ != "tlswarm.agents":
    raise ImportError(f"import tlswarm.agents, not {__name__}: the project's namespace is tlswarm")
