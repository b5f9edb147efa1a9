"""The command line, run launch and supervision, the embedded Zenoh router."""

# The folder installs as tlswarm.coordinator (pyproject's package-dir); run from the project's
# root, the bare name would import a second copy of every module, so it is refused.
if __name__ != "tlswarm.coordinator":
    raise ImportError(
        f"import tlswarm.coordinator, not {__name__}: the project's namespace is tlswarm"
    )
