"""Errors of the application package.

``UserError`` is a mistake of the user (bad file, bad option): the CLI prints its one-line message and
exits with code 2, never a traceback. ``MissionFailure`` is a runtime failure (a failsafe ended the
mission): exit code 1.
"""

from __future__ import annotations


class GroundStationError(Exception):
    """Base class of the application's own errors."""


class UserError(GroundStationError, ValueError):
    """Bad input from the user: a file, a key path, a value. Exit code 2."""


class ConfigError(UserError):
    """A configuration or mission file that does not validate.

    The message names the file, the key path, the bad value and what was expected.
    """

    def __init__(self, file: str, key_path: str, message: str) -> None:
        super().__init__(f"{file}: {key_path}: {message}" if key_path else f"{file}: {message}")
        self.file = file
        self.key_path = key_path
        self.detail = message


class MissionFailure(GroundStationError, RuntimeError):
    """The mission could not be completed (a failsafe fired, the link was lost). Exit code 1."""
