"""Exception root of the quad project (one root, as rosbags does)."""

__all__ = [
    "ConfigError",
    "MissionError",
    "QuadError",
]


class QuadError(Exception):
    """Base class of every error the quad packages raise on purpose."""


class MissionError(QuadError):
    """A mission request that cannot be accepted.

    The message always says which field, what was expected and what came, so that it can be
    forwarded verbatim on ``/quad/status``.
    """

    def __init__(self, field: str, expected: str, got: object) -> None:
        self.field = field
        self.expected = expected
        self.got = got
        shown = repr(got)
        if len(shown) > 120:
            shown = shown[:117] + "..."
        super().__init__(f"{field}: expected {expected}, got {shown}")


class ConfigError(QuadError):
    """A configuration file under ``config/`` is missing or malformed."""
