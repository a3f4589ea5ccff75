"""The vehicle as the daemon knows it: telemetry and lens reports into a snapshot.

The MPC's state (:meth:`VehicleState.snapshot`) and the measured position the gimbal is
aimed from exist only while the local position is fresh (``state_max_age_s``): a stale or
non-finite measurement gives None, which the engagement turns into FAILSAFE. The lens is
the latest report while it is fresh (``lens_max_age_s``); when it is lost, the last
command stands for it (and ``lens_lost`` says so in the status).

Every stream tick :meth:`record` adds the newest vehicle pose, gimbal attitude and lens
state to a :class:`~cinepilot.daemon.history.CameraHistory`, stamped on the daemon's
clock, so the camera can be asked for as it was at a past stamp (an image's exposure).
"""

from __future__ import annotations

import numpy as np

from cinepilot.adapters.vehicle import GeoPoint, LocalPositionNed, VehicleTelemetry
from cinepilot.control.commands import LensSetpoint
from cinepilot.control.mpc import PinnedLens
from cinepilot.core.geometry import FloatArray, camera_rotation, rpy_to_rotation
from cinepilot.daemon.controller import state_vector
from cinepilot.daemon.history import CameraAt, CameraHistory, GimbalSample, LensSample, PoseSample
from cinepilot.daemon.host import DaemonOptions, Host
from cinepilot.messages.lens import LensState
from cinepilot.messages.status import LinkHealth
from cinepilot.recorder import channels as ch


class VehicleState:
    """Reads the host's link telemetry; holds the lens state and the camera's history."""

    def __init__(self, host: Host, options: DaemonOptions) -> None:
        self.host = host
        self.state_max_age_s = options.state_max_age_s
        self.lens_max_age_s = options.lens_max_age_s
        self.lens_state: LensState | None = None
        #: The lens as last commanded (the commander's), standing in for lost lens reports.
        self.last_lens_command: LensSetpoint | None = None
        self.history = CameraHistory()

    @property
    def telemetry(self) -> VehicleTelemetry | None:
        link = self.host.link
        return link.telemetry if link is not None else None

    @property
    def link_alive(self) -> bool:
        link = self.host.link
        return bool(link and link.link_alive)

    def airborne(self) -> bool:
        tel = self.telemetry
        return bool(tel and tel.airborne)

    def origin(self) -> GeoPoint | None:
        """The autopilot's WGS84 origin (GPS_GLOBAL_ORIGIN), once heard."""
        tel = self.telemetry
        return tel.origin if tel is not None else None

    # ------------------------------------------------------------------------- lens
    def set_lens(self, state: LensState, _now_s: float) -> None:
        """A validated lens report (the ``lens/state`` route's sink)."""
        self.lens_state = state
        lens = LensSample(
            state.stamp_s, state.focal_length_mm, state.focus_distance_m, state.f_number
        )
        self.history.lens.add(lens)
        self.host.log(ch.INPUTS_LENS, {"stamp_s": state.stamp_s,
                                       "focal_length_mm": state.focal_length_mm,
                                       "focus_distance_m": state.focus_distance_m,
                                       "f_number": state.f_number})  # fmt: skip

    @property
    def lens_lost(self) -> bool:
        return self.lens_state is None or (
            self.host.now() - self.lens_state.stamp_s > self.lens_max_age_s
        )

    def lens_now(self) -> tuple[float, float, float]:
        """The lens (focal length mm, focus distance m, f-number) the MPC starts from."""
        if not self.lens_lost and self.lens_state is not None:
            s = self.lens_state
            return s.focal_length_mm, s.focus_distance_m, s.f_number
        # Lens telemetry lost: keep commanding from what was last commanded (flagged).
        if self.last_lens_command is not None:
            c = self.last_lens_command
            return c.focal_length_mm, c.focus_distance_m, c.f_number
        p = PinnedLens()
        return p.focal_length_mm, p.focus_distance_m, p.f_number

    # ------------------------------------------------------------------------ state
    def fresh_local_position(self) -> tuple[LocalPositionNed, float] | None:
        """The latest local position and its age (s), or None when there is none or it is
        older than ``state_max_age_s``."""
        tel = self.telemetry
        lp = tel.local_position if tel is not None else None
        if tel is None or lp is None:
            return None
        age = tel.now_s - lp.received_s
        return (lp, age) if 0.0 <= age <= self.state_max_age_s else None

    def snapshot(self) -> tuple[FloatArray, float] | None:
        """The MPC state from the latest telemetry and its time, or None when not fresh."""
        fresh = self.fresh_local_position()
        tel = self.telemetry
        if tel is None or fresh is None:
            return None
        lp = fresh[0]
        att, gim = tel.attitude, tel.gimbal
        if att is None:
            return None
        if gim is not None and gim.yaw_earth_rad is not None:
            pitch, yaw = gim.pitch_rad, gim.yaw_earth_rad
        else:
            pitch, yaw = 0.0, att.yaw_rad
        x = state_vector(np.array(lp.position_ned_m), np.array(lp.velocity_ned_m_s), pitch, yaw,
                         self.lens_now())  # fmt: skip
        if x is None:
            return None
        return x, self.host.now()

    def measured_position(self) -> FloatArray | None:
        """The vehicle's position now (NED, m): the latest fresh local position carried
        forward by its velocity over its age; None when it is stale or not finite."""
        fresh = self.fresh_local_position()
        if fresh is None:
            return None
        lp, age = fresh
        p = np.array(lp.position_ned_m, dtype=float) + age * np.array(lp.velocity_ned_m_s, float)
        return p if bool(np.all(np.isfinite(p))) else None

    # ---------------------------------------------------------------------- history
    def record(self, now_s: float) -> None:
        """Add the newest pose and gimbal attitude to the history, each stamped when it
        was received (on the daemon's clock: ``now_s`` less its age on the link's); a pose
        pairs the latest position and attitude, stamped with the later of the two. Sampled
        at the stream's rate: telemetry between two stream ticks is interpolated over."""
        tel = self.telemetry
        if tel is None:
            return
        lp, att, gim = tel.local_position, tel.attitude, tel.gimbal
        if lp is not None and att is not None:
            received = max(lp.received_s, att.received_s)
            rotation = rpy_to_rotation(att.roll_rad, att.pitch_rad, att.yaw_rad)
            sample = PoseSample(
                now_s - (tel.now_s - received),
                np.array(lp.position_ned_m),
                np.array(lp.velocity_ned_m_s),
                np.asarray(rotation, float),
            )
            if bool(np.all(np.isfinite(sample.position_ned_m))):
                self.history.poses.add(sample)
        if gim is not None and gim.yaw_earth_rad is not None:
            rotation = camera_rotation(gim.roll_rad, gim.pitch_rad, gim.yaw_earth_rad)
            self.history.gimbal.add(
                GimbalSample(now_s - (tel.now_s - gim.received_s), np.asarray(rotation, float))
            )

    def camera_at(self, stamp_s: float) -> CameraAt:
        """The camera as it was at ``stamp_s`` (daemon clock); raises
        :class:`~cinepilot.daemon.history.OutsideHistory` outside the recorded history."""
        return self.history.camera_at(stamp_s)

    # ----------------------------------------------------------------------- health
    def link_health(
        self, ready_to_arm: bool, waiting_for: str | None, identity: str | None
    ) -> LinkHealth:
        """The ``link`` section of the status, with the autopilot part's readiness."""
        tel = self.telemetry
        heartbeat = tel.heartbeat_age_s if tel else None
        return LinkHealth(
            alive=self.link_alive,
            heartbeat_age_s=heartbeat if heartbeat is not None and np.isfinite(heartbeat) else None,
            mode=tel.flight_mode.value if tel else None,
            armed=bool(tel and tel.armed),
            airborne=bool(tel and tel.airborne),
            ready_to_arm=ready_to_arm,
            waiting_for=waiting_for or None,
            identity_problem=identity,
            gimbal_frame=tel.gimbal_frame_note if tel else None,
        )

    def log_vehicle(self) -> None:
        """The vehicle's state on the flight log (every other stream tick)."""
        tel = self.telemetry
        if tel is None or tel.local_position is None:
            return
        att, gim = tel.attitude, tel.gimbal
        cam = (
            [gim.roll_rad, gim.pitch_rad, gim.yaw_earth_rad]
            if gim is not None and gim.yaw_earth_rad is not None
            else None
        )
        self.host.log(ch.VEHICLE_STATE, {
            "stamp_s": self.host.now(), "armed": tel.armed, "mode": tel.flight_mode.value,
            "airborne": tel.airborne,
            "position_ned_m": list(tel.local_position.position_ned_m),
            "velocity_ned_m_s": list(tel.local_position.velocity_ned_m_s),
            "attitude_rpy_rad": [att.roll_rad, att.pitch_rad, att.yaw_rad] if att else None,
            "camera_rpy_rad": cam,
        })  # fmt: skip
