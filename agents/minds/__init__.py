"""The robot minds: one pure step interface, one module per mind, and the selector."""
