"""The log layout's names and version, shared by the recorder and the reader (no heavy imports)."""

FORMAT_VERSION = "1"
"""Version of the log layout (channels, metadata keys). The reader refuses other majors."""
METADATA_NAME = "tlswarm"
PROFILE = "tlswarm"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
