"""The daemon's control logic without I/O: what one MPC tick and one stream tick do.

The asyncio :class:`~cinepilot.daemon.service.Daemon` and the offline evaluation
(:mod:`cinepilot.evaluation.offline`) both run this object, so a number from ``cinepilot
evaluate`` is a number about the product (STYLE principle 13). It holds the tracker, the
shot script and the plan follower; it never reads a clock: every call takes the time on
the caller's clock (the daemon's wall clock, or the evaluation's simulated time), and the
solve itself is the caller's (a solver process for the daemon, in-process offline), so
that the caller decides when a plan takes effect.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cinepilot.control.commands import (
    GimbalCommand,
    LensSetpoint,
    PlanFollower,
    VehicleSetpoint,
    aim_depths,
    with_drag_feed_forward,
)
from cinepilot.control.plan import Plan, SolveFailure
from cinepilot.control.references import HorizonReference
from cinepilot.control.safety import (
    clamp_gimbal_command,
    clamp_lens_setpoint,
    clamp_vehicle_setpoint,
)
from cinepilot.control.settings import MpcSettings
from cinepilot.core import model
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray, camera_rotation
from cinepilot.estimation.tracker import TargetTracker
from cinepilot.shots.references import horizon_reference
from cinepilot.shots.script import ShotScript


@dataclass(frozen=True)
class PlanMargins:
    """How far inside the limits the plan stays (the clamp keeps the limits themselves)."""

    distance_margin_m: float = 0.5
    #: How long the vehicle takes to follow a setpoint: near the geofence, the plan keeps
    #: the distance it covers in that time at full speed on top of the margin above.
    vehicle_lag_s: float = 0.3
    #: The plan stays this far inside the altitude band: the vehicle lags its setpoints.
    altitude_margin_m: float = 0.5


def _inset(bounds: Any, margin: float) -> Any:
    """``bounds`` shrunk by ``margin`` at each end (never past their middle)."""
    margin = min(margin, 0.25 * (bounds.high - bounds.low))
    return replace(bounds, low=bounds.low + margin, high=bounds.high - margin)


def planning_settings(settings: MpcSettings, margins: PlanMargins) -> tuple[MpcSettings, float]:
    """The settings the MPC plans with (limits inset by ``margins``) and the fence margin, m.

    The plan keeps a margin inside the minimum target distance and the geofence: the
    vehicle tracks its setpoints with a lag and the targets are estimates.
    """
    safety = settings.safety
    fence_margin_m = margins.distance_margin_m + margins.vehicle_lag_s * safety.max_speed_m_s
    planned = replace(
        settings,
        safety=replace(
            safety,
            min_target_distance_m=safety.min_target_distance_m + margins.distance_margin_m,
            geofence_radius_m=max(safety.geofence_radius_m - fence_margin_m, 1.0),
            altitude_m=_inset(safety.altitude_m, margins.altitude_margin_m),
        ),
    )
    return planned, fence_margin_m


def state_vector(
    position_ned_m: FloatArray,
    velocity_ned_m_s: FloatArray,
    camera_pitch_rad: float,
    camera_yaw_earth_rad: float,
    lens: tuple[float, float, float],
) -> FloatArray | None:
    """The MPC state from a measurement (NED, m, m/s; camera pitch and earth-frame yaw, rad;
    lens focal length mm, focus distance m, f-number), or None if any of it is not finite."""
    x = model.DroneState(
        np.asarray(position_ned_m, dtype=float), np.asarray(velocity_ned_m_s, dtype=float),
        camera_rotation(0.0, camera_pitch_rad, camera_yaw_earth_rad), *lens,
    ).to_vector()  # fmt: skip
    return x if bool(np.all(np.isfinite(x))) else None


#: MPC ticks start this long before a setpoint tick (see :func:`plan_lead_s`).
PLAN_LEAD_S = 0.025


def plan_lead_s(setpoint_hz: float) -> float:
    """How long before a setpoint tick an MPC tick takes its snapshot and starts: the
    solve's p99 with room (measured 14 ms in `cinepilot sim`), at most half a stream
    period. The daemon and the offline loop both tick at this phase."""
    return min(PLAN_LEAD_S, 0.5 / setpoint_hz)


@dataclass(frozen=True)
class ClampedCommands:
    """One stream tick's commands after the independent clamp (None: not to be sent)."""

    vehicle: VehicleSetpoint | None
    gimbal: GimbalCommand | None
    lens: LensSetpoint | None
    #: Why the clamp changed or refused something, one entry per reason and command.
    reasons: tuple[str, ...]


class TickController:
    """The reference of an MPC tick, the adoption of its plan, and the clamped commands.

    ``limits`` are the configured settings (the clamp's); the MPC plans with
    :func:`planning_settings` of them (``self.planning``), which the caller's solver must
    be built with. ``drag_1_s``: the airframe's linear drag per unit mass
    (``vehicle.drag_1_s``), added to every engaged setpoint's acceleration feed-forward
    after the clamp (:func:`with_drag_feed_forward`). ``command_period_s``: the stream's
    period, for which each gimbal command is held (the follower aims half of it ahead).
    """

    def __init__(
        self,
        limits: MpcSettings,
        camera: CameraModel,
        script: ShotScript,
        tracker: TargetTracker,
        margins: PlanMargins | None = None,
        home_ned_m: FloatArray | None = None,
        drag_1_s: float = 0.0,
        command_period_s: float = 0.05,
    ) -> None:
        if not (math.isfinite(drag_1_s) and drag_1_s >= 0.0):
            raise ValueError(f"drag_1_s must be finite and >= 0, got {drag_1_s!r}")
        self.drag_1_s = drag_1_s
        self.limits = limits
        self.planning, self.fence_margin_m = planning_settings(limits, margins or PlanMargins())
        self.camera = camera
        self.script = script
        self.tracker = tracker
        self.home_ned_m = np.zeros(3) if home_ned_m is None else np.asarray(home_ned_m, float)
        # Each gimbal command is held for a stream period: aim at the middle of it.
        self.follower = PlanFollower(blend_s=limits.dt_s, accel_window_s=limits.dt_s,
                                     gimbal_lead_s=0.5 * command_period_s)  # fmt: skip
        self.targets_fresh = False
        self.clamps: Counter[str] = Counter()
        self._targets_cache: tuple[float, list[FloatArray]] = (-math.inf, [])

    # ----------------------------------------------------------------------- mpc tick
    def reference(self, x: FloatArray, t_s: float, script_start_s: float) -> HorizonReference:
        """What the MPC should achieve over its horizon from the snapshot ``x`` taken at
        ``t_s``, with the script started at ``script_start_s`` (same clock, s).

        Only fresh target estimates count; sets ``targets_fresh``. Raises ValueError when
        the script and the estimates give no reference (the daemon rejects the tick).
        """
        dt, n = self.limits.dt_s, self.limits.horizon
        times = t_s + dt * np.arange(1, n + 1)
        predictions = self.tracker.predict_all(times, t_s)
        fresh = [p for p in predictions.values() if not p.stale]
        self.targets_fresh = bool(fresh)
        plan = self.follower.plan
        predicted_cam = (
            None if plan is None else np.array([plan.sample(tk)[0][model.P] for tk in times])
        )
        return horizon_reference(
            self.script, script_start_s=script_start_s, step_times_s=times, predictions=fresh,
            camera_position_ned_m=x[model.P], camera=self.camera,
            predicted_camera_positions_ned_m=predicted_cam,
            focal_length_mm=float(x[model.FOCAL]),
        )  # fmt: skip

    @property
    def warm_start(self) -> Plan | None:
        """The plan flown now: the solver's warm start."""
        return self.follower.plan

    def adopt(
        self,
        result: Plan | SolveFailure,
        t_effective_s: float,
        reference: HorizonReference | None = None,
    ) -> Plan:
        """Follow the solve's plan (its fallback when it failed) from ``t_effective_s`` on:
        when the solve finished, not when its snapshot was taken. With the ``reference``
        it was solved for, the plan carries its aim depths (the gimbal is then aimed from
        the measured position, :meth:`commands`)."""
        plan = result.fallback if isinstance(result, SolveFailure) else result
        if reference is not None:
            plan = replace(plan, aim_depth_m=aim_depths(plan.states, reference))
        self.follower.update(plan, t_effective_s)
        return plan

    # -------------------------------------------------------------------- stream tick
    def targets_for_clamp(self, now_s: float) -> list[FloatArray]:
        """Target estimates for the clamp, predicted at most every 0.1 s (20 Hz streamer)."""
        if now_s - self._targets_cache[0] >= 0.1 or now_s < self._targets_cache[0]:
            predictions = self.tracker.predict_all([now_s], now_s).values()
            self._targets_cache = (now_s, [p.positions_ned_m[0] for p in predictions])
        return self._targets_cache[1]

    def clamp_vehicle(self, sp: VehicleSetpoint) -> tuple[VehicleSetpoint | None, tuple[str, ...]]:
        out, why = clamp_vehicle_setpoint(
            sp, self.limits.safety, self.home_ned_m, self.targets_for_clamp(sp.stamp_s)
        )
        self.clamps.update(why)
        return out, why

    def clamp_gimbal(self, cmd: GimbalCommand) -> tuple[GimbalCommand | None, tuple[str, ...]]:
        out, why = clamp_gimbal_command(cmd, self.limits.safety)
        self.clamps.update(why)
        return out, why

    def clamp_lens(self, cmd: LensSetpoint) -> tuple[LensSetpoint | None, tuple[str, ...]]:
        out, why = clamp_lens_setpoint(cmd, self.limits.lens)
        self.clamps.update(why)
        return out, why

    def commands(self, now_s: float, measured_ned_m: FloatArray | None = None) -> ClampedCommands:
        """The engaged stream tick: the followed plan's commands at ``now_s``, clamped; the
        gimbal aimed from ``measured_ned_m``, the vehicle's position at ``now_s``, if known.

        Raises LookupError before any plan.
        """
        vehicle, gimbal, lens = self.follower.commands(now_s, measured_ned_m)
        v, why_v = self.clamp_vehicle(vehicle)
        if v is not None:
            # The plan's (net) acceleration is within the limits; the thrust that holds
            # its velocity against the drag comes on top of it.
            v = with_drag_feed_forward(v, self.drag_1_s)
        g, why_g = self.clamp_gimbal(gimbal)
        ls, why_l = self.clamp_lens(lens)
        return ClampedCommands(v, g, ls, why_v + why_g + why_l)
