"""The command line, run launch and supervision, the embedded Zenoh router."""
