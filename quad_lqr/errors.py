"""Errors of quad_lqr, under the project root :class:`quad_msgs_py.errors.QuadError`."""

from quad_msgs_py.errors import ConfigError, QuadError


class ControllerError(QuadError):
    """The controller was used in a way it cannot serve (wrong shapes, bad rate, ...)."""


class ProfileError(ConfigError):
    """``config/controller.yaml`` has no such profile or a malformed one.

    The message names the profile and key, what was expected and what came.
    """


__all__ = ["ControllerError", "ProfileError"]
