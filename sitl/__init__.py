"""Mock MAVLink vehicle (autopilot, gimbal, camera) for tests and ``--sitl`` runs."""

from sitl.vehicle import (
    ARDUPILOT_MODES,
    PX4_MODES,
    Flavour,
    MockVehicle,
    MonotonicClock,
    ReceivedCommand,
    SitlError,
    UnknownModeError,
    VehicleConfig,
    VehicleState,
    px4_custom_mode,
)

__all__ = [
    "ARDUPILOT_MODES",
    "PX4_MODES",
    "Flavour",
    "MockVehicle",
    "MonotonicClock",
    "ReceivedCommand",
    "SitlError",
    "UnknownModeError",
    "VehicleConfig",
    "VehicleState",
    "px4_custom_mode",
]
