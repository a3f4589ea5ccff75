"""What an autopilot firmware decides, as one profile per firmware.

The services (position control, gimbal, telemetry, parameters, heartbeat) do what
both firmwares do and ask their vehicle's profile wherever the two differ: the mode
names and numbers, when the vehicle is ready to arm, how GUIDED/OFFBOARD starts and
times out, the takeoff command, the gimbal's command semantics, output and report
frame, the parameter encoding, the acks and the copter's drag model. A third
firmware is one more subclass.
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from sitl import physics
from sitl.physics import (
    AxisTarget,
    CopterLimits,
    CopterState,
    CopterTarget,
    GimbalLimits,
    GimbalState,
)
from sitl.vehicle.config import Flavour, UnknownModeError, VehicleConfig

if TYPE_CHECKING:
    from sitl.vehicle.gimbal import GimbalService
    from sitl.vehicle.position import PositionControl


class ModeKind(enum.Enum):
    """What the position controller does in a mode."""

    GUIDED = "guided"  # follow external setpoints (GUIDED / OFFBOARD)
    HOLD = "hold"  # hold the position captured on entry
    TAKEOFF = "takeoff"
    LAND = "land"


@dataclass(frozen=True)
class GimbalCommand:
    """One gimbal command as received: angles (rad) and rates (rad/s), NaN where unset
    (never infinite), the yaw angle's frame, and an attitude's roll (0 if none)."""

    pitch_rad: float
    yaw_rad: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    yaw_earth: bool
    roll_rad: float = 0.0


@dataclass(frozen=True)
class GimbalDemand:
    """What one accepted gimbal command sets: the axes' targets and the yaw's frame.

    ``roll_rad`` None leaves the roll target as it was.
    """

    pitch: AxisTarget
    yaw: AxisTarget
    yaw_earth: bool
    roll_rad: float | None = None


class FirmwareProfile(abc.ABC):
    """One autopilot firmware's behaviour where the two differ (stateless)."""

    flavour: ClassVar[Flavour]
    mav_autopilot: ClassVar[int]  # HEARTBEAT's autopilot field
    modes: ClassVar[Mapping[str, int]]  # name -> HEARTBEAT's custom_mode
    initial_mode: ClassVar[str]
    land_mode: ClassVar[str]  # entered by MAV_CMD_NAV_LAND
    hold_mode: ClassVar[str]  # the position hold a pilot (or a lost stream) switches to
    mode_kinds: ClassVar[Mapping[str, ModeKind]]  # a mode not listed holds
    #: The copter's response: as that autopilot's SITL vehicle flies.
    copter_limits: ClassVar[CopterLimits]
    #: Streams sent from boot without a request (msgid -> Hz).
    default_streams_hz: ClassVar[Mapping[int, float]] = {}
    reports_ekf: ClassVar[bool] = False  # EKF_STATUS_REPORT exists
    #: LOCAL_POSITION_NED only once the EKF has an absolute position.
    local_position_needs_estimate: ClassVar[bool] = False
    #: GUIDED setpoints are flown while still on the ground (else only after a takeoff).
    flies_guided_on_ground: ClassVar[bool] = True
    acks_set_mode: ClassVar[bool] = False  # the legacy SET_MODE message gets a COMMAND_ACK
    gimbal_report_component: ClassVar[int]  # who sends GIMBAL_DEVICE_ATTITUDE_STATUS
    gimbal_manager_device_id: ClassVar[int]  # GIMBAL_MANAGER_INFORMATION's device id
    accepts_set_pitchyaw: ClassVar[bool] = True  # GIMBAL_MANAGER_SET_PITCHYAW is applied
    #: The gimbal's angle outputs are the setpoint's at once (else it slews to them).
    direct_mount_output: ClassVar[bool] = False
    #: The parameters cinepilot reads: integers (sent as ``int_param_type``) and floats.
    int_params: ClassVar[Mapping[str, int]]
    int_param_type: ClassVar[int]
    float_params: ClassVar[Mapping[str, float]]

    # ----------------------------------------------------------------- modes
    def custom_mode(self, mode: str) -> int:
        """HEARTBEAT's custom_mode for a mode."""
        return self.modes[mode]

    @abc.abstractmethod
    def requested_number(self, custom: int, main: int, sub: int) -> int:
        """The custom_mode a SET_MODE (custom) / DO_SET_MODE (custom or main, sub) names."""

    def mode_from_numbers(self, custom: int, main: int, sub: int) -> str | None:
        """The mode a SET_MODE / DO_SET_MODE asks for, or None if there is none."""
        number = self.requested_number(custom, main, sub)
        return next((name for name, n in self.modes.items() if n == number), None)

    def check_mode_name(self, mode: str) -> None:
        if mode not in self.modes:
            raise UnknownModeError(f"{self.flavour.value} has no mode {mode!r}")

    def mode_kind(self, mode: str) -> ModeKind:
        return self.mode_kinds.get(mode, ModeKind.HOLD)

    @abc.abstractmethod
    def mode_refusal(self, flight: PositionControl, mode: str) -> int | None:
        """The MAV_RESULT refusing a requested mode now, or None to enter it."""

    def guided_entry_target(
        self, hold: CopterTarget, last_setpoint: CopterTarget | None
    ) -> CopterTarget | None:
        """What GUIDED/OFFBOARD tracks on entry."""
        return last_setpoint

    # ------------------------------------------------------------- readiness
    def position_valid(self, flag: bool, booted_s: float, config: VehicleConfig) -> bool:
        """Whether the EKF has an absolute position ``booted_s`` after boot."""
        return flag

    @abc.abstractmethod
    def arm_refusal(self, flight: PositionControl) -> tuple[int, str] | None:
        """The MAV_RESULT and STATUSTEXT refusing an (unforced) arm now, or None."""

    @abc.abstractmethod
    def prearm_bits(self, prearm_ok: bool) -> tuple[int, int]:
        """SYS_STATUS's pre-arm bit as (present, health) bits to add."""

    # ---------------------------------------------------------------- flight
    @abc.abstractmethod
    def on_setpoint_age(self, flight: PositionControl, age_s: float) -> None:
        """What the setpoint stream's silence of ``age_s`` does (each physics step)."""

    @abc.abstractmethod
    def takeoff(self, flight: PositionControl, altitude: float) -> int:
        """MAV_CMD_NAV_TAKEOFF with param7 ``altitude``: its MAV_RESULT."""

    @abc.abstractmethod
    def after_takeoff(self, flight: PositionControl) -> None:
        """What the vehicle does once it has reached the takeoff altitude."""

    # ---------------------------------------------------------------- gimbal
    @abc.abstractmethod
    def gimbal_demand(self, command: GimbalCommand) -> GimbalDemand | None:
        """What a command sets; None: the firmware ignores it."""

    def step_gimbal(
        self,
        state: GimbalState,
        pitch: AxisTarget,
        body_yaw: AxisTarget,
        limits: GimbalLimits,
        dt_s: float,
    ) -> GimbalState:
        """The gimbal's output over one physics step: a slewing gimbal, or a mount whose
        angle outputs are the setpoint's (:attr:`direct_mount_output`)."""
        law = physics.step_direct_mount if self.direct_mount_output else physics.step_gimbal
        return law(state, pitch, body_yaw, limits, dt_s)

    @abc.abstractmethod
    def gimbal_report(self, gimbal: GimbalService, copter: CopterState) -> Any:
        """The encoded GIMBAL_DEVICE_ATTITUDE_STATUS, in this firmware's frame."""

    # ------------------------------------------------------------ parameters
    def int_param_value(self, value: int) -> float:
        """An integer parameter as PARAM_VALUE's float field carries it."""
        return float(value)
