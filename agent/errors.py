"""The one exceptions module. Library code raises these; only the CLI prints and exits.

Every message says what was wrong and what to do about it, in one line.
"""


class MosquitoError(Exception):
    """Base of every error this project raises on purpose (CLI exit code 2)."""


class ConfigError(MosquitoError):
    """A scenario or vehicles file is invalid: refused before anything starts."""


class WireError(MosquitoError):
    """A sample on the wire could not be decoded or failed validation (dropped and counted)."""


class TransportError(MosquitoError):
    """A Zenoh session could not be opened or a peer did not answer in time."""


class RunError(MosquitoError):
    """A multi-process run could not start or did not finish cleanly."""


class LogError(MosquitoError):
    """An MCAP log is missing, foreign, truncated beyond recovery, or from a future schema."""


class HardwareError(MosquitoError):
    """Mocap, serial port or Arduino trouble in the ground station."""


class FutureSchemaError(WireError):
    """A sample or log written by a newer mosquito-swarm (schema version above this code's)."""


class MissingExtraError(MosquitoError):
    """A command needs an optional dependency that is not installed (`agent.extras.require`)."""
