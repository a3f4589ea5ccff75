"""The vehicle link's named errors: one base, one subclass per way an operation fails.

Errors that mean "the caller gave a bad value" also subclass ``ValueError``, so code that
validates input can catch them without knowing the link.
"""

from __future__ import annotations


class VehicleLinkError(RuntimeError):
    """Base of the vehicle link's errors."""


class UnknownBackendError(VehicleLinkError, ValueError):
    """``open_vehicle_link`` was asked for a backend that does not exist."""


class LinkSettingsError(VehicleLinkError, ValueError):
    """A :class:`LinkSettings` field is out of range; the message names the field."""


class NonFiniteValueError(VehicleLinkError, ValueError):
    """An outgoing value is NaN or infinite; it was refused before reaching the wire."""


class SigningKeyError(VehicleLinkError, ValueError):
    """The MAVLink 2 signing key file cannot be used."""


class SigningKeyPermissionError(SigningKeyError):
    """The signing key file is readable or writable by group or others."""


class SigningKeyFormatError(SigningKeyError):
    """The signing key file holds neither 32 raw bytes nor 64 hexadecimal characters."""


class SigningNotSupportedError(VehicleLinkError):
    """The selected backend cannot sign MAVLink 2 traffic."""


class CommandParamsError(VehicleLinkError, ValueError):
    """A command was given more than the 7 parameters COMMAND_LONG carries."""


class CommandTimeoutError(VehicleLinkError):
    """No COMMAND_ACK arrived for a command after every retry."""


class LinkClosedError(VehicleLinkError):
    """The link was closed (or never started) while an operation needed it."""


class FlightCommandsNotAllowedError(VehicleLinkError):
    """Arming, mode changes, takeoff and landing are disabled by the settings."""


class MissingTelemetryError(VehicleLinkError):
    """An operation needs telemetry that has not arrived yet (home position, ...)."""


class BackendUnavailableError(VehicleLinkError):
    """The backend could not connect to the vehicle or lacks a capability."""
