"""The interface of an autopilot profile: every rule in which one firmware differs from another.

A profile is a frozen object, one per firmware (:mod:`.ardupilot`, :mod:`.px4`), chosen by
name through :func:`cinepilot.adapters.autopilot.autopilot_profile`. Both link backends and
the daemon ask the profile instead of branching on the autopilot, so a third firmware is one
new module with one subclass (plus its name in :class:`AutopilotFlavour` and the registry).

What a profile answers, and who asks:

- the flight modes: :meth:`~AutopilotProfile.decode_mode` (HEARTBEAT ``custom_mode`` to a
  :class:`FlightMode`), ``guided_mode_params`` / ``land_mode_params`` (MAV_CMD_DO_SET_MODE
  params, the base-mode flag first) and ``guided_mode_name``; the links;
- the guided switch: ``streams_before_guided`` (the firmware accepts its guided mode only
  while setpoints already stream, PX4's OFFBOARD), ``takeover_lockout_s`` (after the pilot
  left the guided mode, setpoints stop for this long so they cannot pull the vehicle back)
  and :meth:`~AutopilotProfile.should_prestream`; the daemon;
- the autostart: ``autostart_order`` (the order of guided switch, arm, takeoff and the climb
  wait) and ``guided_settle_s`` (how long setpoints stream before a guided switch that comes
  after the climb); the daemon;
- arming: :meth:`~AutopilotProfile.arming_readiness`, read the way the firmware reports it;
  the daemon;
- the guided controller's own limits: ``guided_limits`` (parameter, scale to SI, limit); the
  daemon's check of the plan against them;
- the gimbal's report frame: :meth:`~AutopilotProfile.gimbal_report_frame` (one rule for both
  backends), ``mount_parameters`` / :meth:`~AutopilotProfile.mount_frame` (the parameters that
  tell a mount's frame) and :meth:`~AutopilotProfile.precompensates_servo_mount`; the links;
- parameters: :meth:`~AutopilotProfile.decode_parameter` (how an integer PARAM_VALUE is
  carried in its float field); the pymavlink link;
- the takeoff: :meth:`~AutopilotProfile.takeoff_command` (MAV_CMD_NAV_TAKEOFF params and
  whether they go as COMMAND_INT in the global frame); the pymavlink link.

A profile holds no state and does no I/O; a changed rule is a ``dataclasses.replace`` of it.
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

from cinepilot.adapters.gimbal_frames import GimbalReportFrame
from cinepilot.adapters.telemetry import AutopilotFlavour, FlightMode, SysStatus, VehicleTelemetry

#: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: DO_SET_MODE's param1 when param2.. are custom modes.
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
#: SYS_STATUS sensor bit that reports the autopilot's pre-arm checks (MAV_SYS_STATUS_SENSOR).
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
#: The gimbal report setting's fixed frames ("auto" leaves it to the profile's rule).
REPORT_FRAME_SETTINGS = {"protocol": GimbalReportFrame.PROTOCOL, "body": GimbalReportFrame.BODY}


class AutostartStep(enum.Enum):
    """One step of the simulator's way into a flight (see ``autostart_order``)."""

    GUIDED = "guided mode"
    ARM = "arm"
    TAKEOFF = "takeoff"
    CLIMB = "climb"  # wait until the vehicle reached its takeoff altitude


class GuidedLimit(NamedTuple):
    """A limit of the guided controller: its parameter, the scale of its value to SI, and
    which of the plan's limits it bounds (``horizontal_acceleration``, ``climb_rate``, ...)."""

    parameter: str
    scale: float
    limit: str


@dataclass(frozen=True)
class TakeoffCommand:
    """MAV_CMD_NAV_TAKEOFF's seven params; with ``global_frame`` it goes as COMMAND_INT in
    MAV_FRAME_GLOBAL, params 5/6 being latitude/longitude in degrees."""

    params: tuple[float, ...]
    global_frame: bool = False


@dataclass(frozen=True)
class ReportFrame:
    """How a gimbal's GIMBAL_DEVICE_ATTITUDE_STATUS is read, and why (None: nothing to say)."""

    frame: GimbalReportFrame
    note: str | None = None


@dataclass(frozen=True)
class ArmingReadiness:
    """Whether the autopilot can be armed for a guided flight, and if not what is missing."""

    ready: bool
    waiting_for: str  # empty when ready

    def describe(self) -> str:
        return "ready to arm" if self.ready else f"waiting for {self.waiting_for}"


@dataclass(frozen=True)
class AutopilotProfile(abc.ABC):
    """The rules of one firmware family (see the module's docstring for who asks what)."""

    flavour: AutopilotFlavour
    #: HEARTBEAT.autopilot (MAV_AUTOPILOT) of this firmware.
    mav_autopilot: int
    #: DO_SET_MODE params of the mode in which external setpoints are flown.
    guided_mode_params: tuple[int, ...]
    #: What the firmware calls that mode (GUIDED, OFFBOARD), for events.
    guided_mode_name: str
    #: DO_SET_MODE params of the mode that lands where the vehicle is.
    land_mode_params: tuple[int, ...]
    #: The guided mode is accepted only while setpoints already stream (and they must
    #: keep streaming): stream them from READY on, before the switch.
    streams_before_guided: bool
    #: After the pilot left the guided mode, no setpoints stream for this long (s), so a
    #: firmware that re-enters its guided mode on a stream is not pulled back into it.
    takeover_lockout_s: float
    #: The order of the autostart; a GUIDED after CLIMB waits ``guided_settle_s`` first.
    autostart_order: tuple[AutostartStep, ...]
    #: Setpoints stream this long (s) before a guided switch made after the climb.
    guided_settle_s: float
    #: The guided controller's own limits, read from its parameters.
    guided_limits: tuple[GuidedLimit, ...]
    #: The firmware's servo mount subtracts the vehicle's lean from a target only to first
    #: order: a body-frame mount then gets targets pre-compensated for the lean.
    servo_mount_first_order: bool
    #: The frame assumed for a mount on the autopilot's own component whose parameters
    #: cannot be read (the MAVSDK backend never reads them).
    unread_mount_frame: GimbalReportFrame
    #: The pre-arm bit must be healthy only where SYS_STATUS marks it enabled (ArduPilot,
    #: ARMING_CHECK on); False: always (PX4 sets only the health bit).
    prearm_bit_only_when_enabled: bool
    #: Arming waits for a home and a global position (the takeoff needs them).
    needs_home_to_arm: bool

    @property
    def name(self) -> str:
        """The profile's config name (``vehicle.autopilot``)."""
        return self.flavour.value

    # modes ----------------------------------------------------------------------------
    @abc.abstractmethod
    def decode_mode(self, custom_mode: int) -> FlightMode:
        """What a copter's HEARTBEAT ``custom_mode`` means to cinepilot."""

    # the guided switch ------------------------------------------------------------------
    def should_prestream(
        self, now_s: float, left_guided_s: float, lockout_s: float | None = None
    ) -> bool:
        """Whether setpoints stream while READY: only where the guided mode needs a live
        stream, and not within the takeover lockout (``lockout_s`` overrides the profile's)
        after the pilot left the guided mode at ``left_guided_s`` (same clock as ``now_s``)."""
        lockout = self.takeover_lockout_s if lockout_s is None else lockout_s
        return self.streams_before_guided and now_s - left_guided_s > lockout

    @property
    def autostart_before_climb(self) -> tuple[AutostartStep, ...]:
        """The autostart's steps up to the takeoff (retried together while ready)."""
        order = self.autostart_order
        return order[: order.index(AutostartStep.CLIMB)]

    @property
    def autostart_after_climb(self) -> tuple[AutostartStep, ...]:
        """The autostart's steps once the takeoff altitude is reached."""
        order = self.autostart_order
        return order[order.index(AutostartStep.CLIMB) + 1 :]

    # arming -----------------------------------------------------------------------------
    def arming_readiness(self, t: VehicleTelemetry, max_age_s: float = 3.0) -> ArmingReadiness:
        """What the vehicle still needs before it accepts an arm in its guided mode.

        In order: a live HEARTBEAT; the firmware's own estimator report
        (:meth:`estimator_wait`); a position estimate (LOCAL_POSITION_NED); SYS_STATUS with
        its pre-arm bit healthy where the firmware checks it; a home and a global position
        where the takeoff needs them. Every report must be younger than ``max_age_s``. The
        autopilot's own last "PreArm:" text is quoted when it explains the wait.
        """

        def fresh(received_s: float) -> bool:
            return t.now_s - received_s <= max_age_s

        def waiting(what: str) -> ArmingReadiness:
            why = f" (autopilot: {t.prearm_text!r})" if t.prearm_text else ""
            return ArmingReadiness(False, what + why)

        if t.heartbeat_s is None or t.heartbeat_age_s > max_age_s:
            return ArmingReadiness(False, "the autopilot's HEARTBEAT")
        estimator = self.estimator_wait(t, max_age_s)
        if estimator is not None:
            return waiting(estimator)
        if t.local_position is None or not fresh(t.local_position.received_s):
            return waiting("a position estimate (LOCAL_POSITION_NED)")
        st = t.sys_status
        if st is None or not fresh(st.received_s):
            return waiting("the system status (SYS_STATUS)")
        if self._prearm_checked(st) and not st.health & MAV_SYS_STATUS_PREARM_CHECK:
            return waiting("the pre-arm checks to pass")
        if self.needs_home_to_arm and (t.home is None or t.global_position is None):
            return waiting("a home position and a global position (needed for the takeoff)")
        return ArmingReadiness(True, "")

    def estimator_wait(self, t: VehicleTelemetry, max_age_s: float) -> str | None:
        """What the firmware's estimator report still lacks for a guided arm, or None."""
        return None

    def _prearm_checked(self, st: SysStatus) -> bool:
        return not self.prearm_bit_only_when_enabled or bool(
            st.enabled & MAV_SYS_STATUS_PREARM_CHECK
        )

    # the gimbal -------------------------------------------------------------------------
    def gimbal_report_frame(
        self, setting: str, from_autopilot: bool, mount: Mapping[str, float] | None = None
    ) -> ReportFrame:
        """How to read a gimbal's attitude status: the one rule of both backends.

        ``setting`` "protocol" or "body" is taken as it is. With "auto", a report from
        another component than the autopilot is a gimbal device speaking gimbal protocol
        v2; one from the autopilot's own component is a mount the firmware drives itself,
        read as its ``mount`` parameters say (:meth:`mount_frame`), or as
        ``unread_mount_frame`` when they were not read (None).
        """
        fixed = REPORT_FRAME_SETTINGS.get(setting)
        if fixed is not None:
            return ReportFrame(fixed)
        if not from_autopilot:
            return ReportFrame(GimbalReportFrame.PROTOCOL)
        if mount is None:
            frame = self.unread_mount_frame
            return ReportFrame(frame, f"mount parameters unreadable: assuming {frame.value} frame")
        return self.mount_frame(mount)

    @abc.abstractmethod
    def mount_parameters(self, device: int) -> tuple[str, ...]:
        """The parameters that tell how the mount of gimbal ``device`` reports."""

    @abc.abstractmethod
    def mount_frame(self, values: Mapping[str, float]) -> ReportFrame:
        """The report frame of a mount whose :meth:`mount_parameters` have ``values``."""

    def precompensates_servo_mount(self, frame: GimbalReportFrame) -> bool:
        """Whether angle targets are pre-compensated for the vehicle's lean
        (:func:`cinepilot.adapters.gimbal_frames.gimbal_angle_target`)."""
        return self.servo_mount_first_order and frame is GimbalReportFrame.BODY

    # parameters and commands ----------------------------------------------------------
    def decode_parameter(self, value: float, param_type: int) -> float:
        """A PARAM_VALUE's value as a number (``param_type`` is its MAV_PARAM_TYPE)."""
        return value

    @abc.abstractmethod
    def takeoff_command(self, altitude_m: float, t: VehicleTelemetry) -> TakeoffCommand:
        """MAV_CMD_NAV_TAKEOFF to ``altitude_m`` above home, from the telemetry ``t``.

        Raises :class:`cinepilot.adapters.errors.MissingTelemetryError` when the firmware
        needs telemetry that has not arrived.
        """
