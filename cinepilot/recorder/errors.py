"""Named errors of the flight recorder.

Settings and programming errors raise at once; I/O errors while flying are counted in
the recorder's stats instead (see :class:`~cinepilot.recorder.mcap_log.FlightRecorder`).
"""

from __future__ import annotations


class RecorderError(RuntimeError):
    """Base of the recorder's errors."""


class RecorderConfigError(RecorderError, ValueError):
    """Invalid recorder settings or channel definitions."""


class UnknownChannelError(RecorderError, LookupError):
    """A write to a channel that was not declared when the recorder was created."""

    def __init__(self, channel: str, known: list[str]) -> None:
        super().__init__(f"unknown channel {channel!r}; declared channels: {', '.join(known)}")
        self.channel = channel


class PayloadError(RecorderError, ValueError):
    """A payload or stamp that cannot be logged (not JSON, missing required fields)."""


class RecorderClosedError(RecorderError):
    """A write after :meth:`FlightRecorder.close`."""


class LogExistsError(RecorderError, FileExistsError):
    """The log file (or one of its numbered segments) exists: logs are never overwritten."""


class LogFormatError(RecorderError, ValueError):
    """The file is not an MCAP log (bad magic) or its closed index is corrupt."""
