"""Plans to commands, and the independent clamp before every send."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cinepilot.control.commands import (
    MAX_AIM_OFFSET_M,
    GimbalCommand,
    LensSetpoint,
    PlanFollower,
    VehicleSetpoint,
    aim_depths,
    aimed_from,
    with_drag_feed_forward,
)
from cinepilot.control.fallback import hold_plan
from cinepilot.control.plan import Plan
from cinepilot.control.references import HorizonReference, PointReference, StepReference
from cinepilot.control.safety import (
    clamp_gimbal_command,
    clamp_lens_setpoint,
    clamp_vehicle_setpoint,
)
from cinepilot.control.settings import LensLimits, SafetyLimits
from cinepilot.core import model
from cinepilot.core.camera import CameraModel, project
from cinepilot.core.geometry import camera_rotation, camera_rpy, look_at

LIMITS = SafetyLimits()
HOME = np.zeros(3)


def setpoint(p=(0.0, 0.0, -5.0), v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0), yaw=0.0):
    return VehicleSetpoint(0.0, np.array(p, float), np.array(v, float), np.array(a, float), yaw)


def test_non_finite_setpoints_are_refused():
    for bad in (
        setpoint(p=(math.nan, 0, -5)),
        setpoint(v=(0, math.inf, 0)),
        setpoint(yaw=math.nan),
    ):
        out, why = clamp_vehicle_setpoint(bad, LIMITS, HOME)
        assert out is None and why == ("non_finite",)


def test_min_distance_geofence_altitude_speed_acceleration():
    target = np.array([0.0, 0.0, 0.0])
    out, why = clamp_vehicle_setpoint(setpoint(p=(0.5, 0.0, -1.5)), LIMITS, HOME, [target])
    assert out is not None and "min_target_distance" in why
    assert np.linalg.norm(out.position_ned_m - target) >= LIMITS.min_target_distance_m - 1e-9
    out, why = clamp_vehicle_setpoint(setpoint(p=(100.0, 0.0, -5.0)), LIMITS, HOME)
    assert "geofence" in why and np.hypot(*out.position_ned_m[:2]) <= LIMITS.geofence_radius_m
    out, why = clamp_vehicle_setpoint(setpoint(p=(0.0, 0.0, -100.0)), LIMITS, HOME)
    assert "altitude" in why and -out.position_ned_m[2] == pytest.approx(LIMITS.altitude_m.high)
    out, why = clamp_vehicle_setpoint(setpoint(p=(0.0, 0.0, 0.0)), LIMITS, HOME)
    assert "altitude" in why and -out.position_ned_m[2] == pytest.approx(LIMITS.altitude_m.low)
    out, why = clamp_vehicle_setpoint(setpoint(v=(10.0, 10.0, 0.0), a=(9.0, 0, 0)), LIMITS, HOME)
    assert {"speed", "acceleration"} <= set(why)
    assert np.linalg.norm(out.velocity_ned_m_s) == pytest.approx(LIMITS.max_speed_m_s)
    assert out.acceleration_ned_m_s2[0] == LIMITS.max_acceleration_m_s2
    # The horizontal limit is on the norm (the tilt): each axis inside, the sum over.
    a = 0.8 * LIMITS.max_acceleration_m_s2
    out, why = clamp_vehicle_setpoint(setpoint(a=(a, -a, 0.0)), LIMITS, HOME)
    assert "acceleration" in why
    assert np.hypot(*out.acceleration_ned_m_s2[:2]) == pytest.approx(LIMITS.max_acceleration_m_s2)
    assert out.acceleration_ned_m_s2[0] == pytest.approx(-out.acceleration_ned_m_s2[1])


finite = st.floats(-1e6, 1e6)


@given(st.tuples(finite, finite, finite), st.tuples(finite, finite, finite),
       st.tuples(finite, finite, finite), finite)  # fmt: skip
def test_whatever_goes_in_what_comes_out_is_within_limits(p, v, a, yaw):
    target = np.array([3.0, 4.0, 0.0])
    out, _ = clamp_vehicle_setpoint(setpoint(p, v, a, yaw), LIMITS, HOME, [target])
    assert out is not None
    pos = out.position_ned_m
    assert np.all(np.isfinite(pos))
    assert LIMITS.altitude_m.low - 1e-9 <= -pos[2] <= LIMITS.altitude_m.high + 1e-9
    assert np.hypot(pos[0], pos[1]) <= LIMITS.geofence_radius_m + 1e-9
    assert np.linalg.norm(out.velocity_ned_m_s) <= LIMITS.max_speed_m_s + 1e-9
    acc = out.acceleration_ned_m_s2
    assert np.hypot(acc[0], acc[1]) <= LIMITS.max_acceleration_m_s2 * (1.0 + 1e-12)
    assert abs(acc[2]) <= LIMITS.acceleration_box_m_s2[2]
    assert -math.pi <= out.yaw_rad <= math.pi


def test_gimbal_and_lens_clamps():
    out, why = clamp_gimbal_command(GimbalCommand(0.0, -3.0, 0.0, 5.0, -5.0), LIMITS)
    assert out.pitch_rad == LIMITS.gimbal_pitch_rad.low and abs(out.pitch_rate_rad_s) <= 1.0
    assert clamp_gimbal_command(GimbalCommand(0.0, math.nan, 0, 0, 0), LIMITS)[0] is None
    lens = LensLimits()
    out, why = clamp_lens_setpoint(LensSetpoint(0.0, 1000.0, 0.1, 50.0, 99.0, -99.0, 0.0), lens)
    assert why == ("lens_range",)
    assert out.focal_length_mm == lens.focal_length_mm.high
    assert out.focus_distance_m == lens.focus_distance_m.low
    assert out.f_number == lens.f_number.high
    assert out.focal_rate_mm_s == lens.focal_rate_mm_s
    assert clamp_lens_setpoint(LensSetpoint(0.0, math.inf, 1, 1, 0, 0, 0), lens)[0] is None


def state(p, v=(0.0, 0.0, 0.0)):
    return model.DroneState(np.array(p, float), np.array(v, float), camera_rotation(0, 0, 0),
                            35.0, 5.0, 4.0).to_vector()  # fmt: skip


def test_follower_blends_re_plans_without_steps():
    first = hold_plan(state((0, 0, -5), (2.0, 0, 0)), 0.0, 0.3, 5, 3.0)
    # The re-plan starts from a measured state away from where the first plan is.
    second = hold_plan(state((0.4 + 0.6, 0, -5), (2.0, 0, 0)), 0.3, 0.3, 5, 3.0)
    f = PlanFollower(blend_s=0.3)
    f.update(first, 0.0)
    before = f.vehicle_setpoint(0.3 - 1e-6).position_ned_m
    f.update(second, 0.3)
    after = f.vehicle_setpoint(0.3).position_ned_m
    assert np.allclose(before, after, atol=1e-4)
    later = f.vehicle_setpoint(0.6 + 1e-6).position_ned_m
    assert np.allclose(later, second.sample(0.6 + 1e-6)[0][model.P], atol=1e-6)
    # Sampled finely, the stream moves no faster than the plans' 2 m/s plus the blend's
    # catch-up of their disagreement (smoothstep: at most 1.5 x gap / 0.3 s).
    gap = float(np.linalg.norm(second.states[0][model.P] - first.sample(0.3)[0][model.P]))
    ts = np.linspace(0.0, 1.2, 241)
    f2 = PlanFollower(blend_s=0.3)
    f2.update(first, 0.0)
    pts = []
    for t in ts:
        if t >= 0.3 and f2.plan is first:
            f2.update(second, 0.3)
        pts.append(f2.vehicle_setpoint(t).position_ned_m)
    steps = np.linalg.norm(np.diff(np.array(pts), axis=0), axis=1)
    assert steps.max() <= (2.0 + 1.5 * gap / 0.3 + 0.1) * (ts[1] - ts[0])


def test_follower_needs_a_plan():
    with pytest.raises(LookupError):
        PlanFollower().vehicle_setpoint(0.0)


def test_braking_envelope_lets_the_vehicle_stop_before_the_fence_and_the_floor():
    limits = SafetyLimits(geofence_radius_m=12.0, max_acceleration_m_s2=3.0)
    decel = 1.5  # half the acceleration limit
    home = np.zeros(3)

    def clamp(p, v):  # type: ignore[no-untyped-def]
        sp = VehicleSetpoint(0.0, np.array(p, float), np.array(v, float), np.zeros(3), 0.0)
        out, why = clamp_vehicle_setpoint(sp, limits, home)
        assert out is not None
        return out.velocity_ned_m_s, why

    # 1 m from the fence, heading out at 4 m/s: only what can be shed in 1 m remains.
    v, why = clamp([0.0, 11.0, -5.0], [0.0, 4.0, 0.0])
    assert v[1] == pytest.approx(math.sqrt(2 * decel * 1.0)) and "geofence_braking" in why
    # Inward and tangential motion are untouched.
    v, why = clamp([0.0, 11.0, -5.0], [3.0, -4.0, 0.0])
    assert np.allclose(v, [3.0, -4.0, 0.0]) and not why
    # Far from every limit nothing changes.
    v, why = clamp([0.0, 2.0, -5.0], [0.0, 4.0, 0.0])
    assert np.allclose(v, [0.0, 4.0, 0.0]) and not why
    # Sinking towards the floor (1 m above home) from 1.5 m: at most sqrt(2 a 0.5).
    v, why = clamp([0.0, 0.0, -1.5], [0.0, 0.0, 3.0])
    assert v[2] == pytest.approx(math.sqrt(2 * decel * 0.5)) and "altitude_braking" in why
    # At the fence itself nothing may point outward.
    v, _ = clamp([0.0, 12.0, -5.0], [0.0, 2.0, 0.0])
    assert v[1] == pytest.approx(0.0, abs=1e-12)


def test_acceleration_feed_forward_has_no_pulse_at_a_re_plan():
    # Two plans that brake the same way, the second starting 1 m/s slower (a re-plan from
    # a vehicle lagging its setpoints): the velocity blends over 0.3 s, but the sent
    # acceleration stays between the plans' own, with no (v_new - v_old) / blend pulse.
    first = hold_plan(state((0, 0, -5), (3.0, 0, 0)), 0.0, 0.3, 5, 3.0)
    second = hold_plan(state((0.9, 0, -5), (2.0, 0, 0)), 0.3, 0.3, 5, 3.0)
    f = PlanFollower(blend_s=0.3, accel_window_s=0.3)
    f.update(first, 0.0)
    f.update(second, 0.3)
    sent = [f.vehicle_setpoint(t).acceleration_ned_m_s2[0] for t in np.linspace(0.3, 0.6, 31)]
    planned = [p.inputs[:, 0] for p in (first, second)]
    low = min(float(np.min(a)) for a in planned) - 1e-9
    assert min(sent) >= low and max(sent) <= 1e-9  # braking only: never a forward kick


def aimed_plan():
    """A hold 10 m from a target, looking at it, and a reference framing two of its points
    at 10 m depth (one off the axis) and one point of weight 0 at 30 m."""
    p0 = np.array([0.0, 0.0, -5.0])
    target = np.array([10.0, 0.0, -3.0])
    rot = look_at(p0, target)
    x = model.DroneState(p0, np.zeros(3), rot, 50.0, 10.0, 4.0).to_vector()
    plan = hold_plan(x, 0.0, 0.3, 5, 3.0)
    # The off-axis point at the same depth along the axis (10.2 m).
    depth = float(rot[:, 2] @ (target - p0))
    off_axis = target + 1.0 * rot[:, 0]
    points = (
        PointReference("man", "nose", target, (480.0, 270.0), 1.0),
        PointReference("man", "hand", off_axis, (600.0, 270.0), 1.0),
        PointReference("woman", "nose", p0 + 30.0 * rot[:, 2], (100.0, 100.0), 0.0),
    )
    ref = HorizonReference(steps=tuple(StepReference(points=points) for _ in range(5)))
    return plan, ref, depth, (target, off_axis)


def test_aim_depth_is_the_framed_points_depth_along_the_axis():
    plan, ref, depth, _ = aimed_plan()
    assert np.allclose(aim_depths(plan.states, ref), depth, atol=1e-9)
    # Nothing framed (weights 0) or only points behind the camera: no aim depth.
    unframed = HorizonReference(steps=tuple(
        StepReference(points=(PointReference("m", "n", np.array([10.0, 0, -3]), (0, 0), 0.0),
                              PointReference("m", "b", np.array([-10.0, 0, -5]), (0, 0), 1.0)))
        for _ in range(5)))  # fmt: skip
    assert np.all(aim_depths(plan.states, unframed) == 0.0)
    assert np.all(aim_depths(plan.states, HorizonReference(steps=())) == 0.0)


def test_gimbal_is_aimed_from_the_measured_position():
    # The vehicle is 0.3 m right of and 0.2 m above its setpoint (PX4 SITL lags its
    # setpoints by 0.1-0.2 m while it moves): with the plan's own attitude the framed
    # points move ~40 px at 50 mm; aimed from where the vehicle is they keep their place.
    plan, ref, _depth, points = aimed_plan()
    plan = replace(plan, aim_depth_m=aim_depths(plan.states, ref))
    f = PlanFollower(blend_s=0.3)
    f.update(plan, 0.0)
    cam = CameraModel()
    planned_p = plan.states[0][model.P]
    planned_rot = plan.states[0][model.ROT].reshape(3, 3)
    measured = planned_p + np.array([0.0, 0.3, -0.2])
    vehicle, gimbal, _ = f.commands(0.1, measured)
    plain_vehicle, plain, _ = f.commands(0.1)
    # The vehicle's setpoint is the plan's; without a measurement the gimbal is too.
    assert np.allclose(vehicle.position_ned_m, plain_vehicle.position_ned_m)
    _, pitch0, yaw0 = camera_rpy(planned_rot)
    assert (plain.pitch_rad, plain.yaw_rad) == pytest.approx((pitch0, yaw0), abs=1e-9)
    aimed_rot = camera_rotation(0.0, gimbal.pitch_rad, gimbal.yaw_rad)
    for point in points:
        want = np.asarray(project(cam, planned_rot, planned_p, point, 50.0), float).ravel()
        aimed = np.asarray(project(cam, aimed_rot, measured, point, 50.0), float).ravel()
        unaimed = np.asarray(project(cam, planned_rot, measured, point, 50.0), float).ravel()
        # On the axis exact; 1 m off it, 1.3 px is left (second order: the camera stays
        # level, it does not roll with the offset).
        assert np.linalg.norm(unaimed - want) > 30.0
        assert np.linalg.norm(aimed - want) < 2.0
        assert np.linalg.norm(aimed - want) < 0.05 * np.linalg.norm(unaimed - want)
    # No correction where the plan frames nothing.
    g = PlanFollower(blend_s=0.3)
    g.update(replace(plan, aim_depth_m=np.zeros(6)), 0.0)
    assert (g.commands(0.1, measured)[1].pitch_rad, g.commands(0.1, measured)[1].yaw_rad) == (
        pytest.approx(pitch0), pytest.approx(yaw0))  # fmt: skip


def test_gimbal_is_aimed_half_a_stream_period_ahead():
    # The autopilot holds a gimbal command until the next one: aimed at the plan's camera
    # half a period later, the held angle is centred on the interval it is held for,
    # instead of trailing the plan by up to a whole period.
    yaw_rate = 0.5  # rad/s, the level camera turning while the vehicle flies east at 2 m/s
    u = np.zeros(model.NU)
    u[model.OMEGA.start + 1] = yaw_rate  # about the camera's y axis: earth yaw when level
    x = model.DroneState(np.array([0.0, 0.0, -5.0]), np.array([0.0, 2.0, 0.0]),
                         camera_rotation(0.0, 0.0, 0.0), 35.0, 5.0, 4.0).to_vector()  # fmt: skip
    states = [x]
    for _ in range(5):
        states.append(np.asarray(model.step(states[-1], u, 0.3), dtype=float).ravel())
    plan = Plan(0.0, 0.3, np.array(states), np.tile(u, (5, 1)), aim_depth_m=np.full(6, 10.0))
    period = 0.05
    led = PlanFollower(blend_s=0.3, gimbal_lead_s=0.5 * period)
    plain = PlanFollower(blend_s=0.3)
    led.update(plan, 0.0)
    plain.update(plan, 0.0)
    t = 0.4
    vehicle, gimbal, lens = led.commands(t)
    plain_vehicle, plain_gimbal, plain_lens = plain.commands(t)
    # Only the gimbal's angles lead; the vehicle and the lens are the plan's at t.
    assert np.array_equal(vehicle.position_ned_m, plain_vehicle.position_ned_m)
    assert vehicle.yaw_rad == plain_vehicle.yaw_rad
    assert lens == plain_lens
    ahead = plain.commands(t + 0.5 * period)[1]
    assert (gimbal.pitch_rad, gimbal.yaw_rad) == pytest.approx((ahead.pitch_rad, ahead.yaw_rad))
    assert gimbal.yaw_rad - plain_gimbal.yaw_rad == pytest.approx(yaw_rate * 0.5 * period, rel=0.05)
    # Held over [t, t + period], the command is at most half a period's turn from the plan.
    worst = max(abs(gimbal.yaw_rad - plain.commands(t + dt)[1].yaw_rad)
                for dt in np.linspace(0.0, period, 11))  # fmt: skip
    assert worst == pytest.approx(yaw_rate * 0.5 * period, rel=0.05)
    # Aimed from a measured position: the measurement moves on with the plan over the lead.
    measured = plan.sample(t)[0][model.P] + np.array([0.0, 0.0, -0.3])
    x_ahead = plan.sample(t + 0.5 * period)[0]
    want = aimed_from(x_ahead[model.P], x_ahead[model.ROT].reshape(3, 3), 10.0,
                      measured + x_ahead[model.P] - plan.sample(t)[0][model.P])  # fmt: skip
    assert (led.commands(t, measured)[1].pitch_rad, led.commands(t, measured)[1].yaw_rad) == (
        pytest.approx(want))  # fmt: skip
    with pytest.raises(ValueError):
        PlanFollower(gimbal_lead_s=-0.01)


def test_aim_correction_is_bounded():
    # A vehicle far from its setpoint is not a tracking error the gimbal should take up:
    # the offset is clipped to MAX_AIM_OFFSET_M along its direction.
    plan, _ref, depth, _ = aimed_plan()
    p = plan.states[0][model.P]
    rot = plan.states[0][model.ROT].reshape(3, 3)
    far = aimed_from(p, rot, depth, p + np.array([0.0, 5.0, 0.0]))
    clipped = aimed_from(p, rot, depth, p + np.array([0.0, MAX_AIM_OFFSET_M, 0.0]))
    assert far == pytest.approx(clipped, abs=1e-12)
    assert aimed_from(p, rot, depth, p) == pytest.approx(camera_rpy(rot)[1:], abs=1e-12)


def test_drag_feed_forward_adds_the_thrust_that_holds_the_planned_velocity():
    sp = setpoint(v=(3.0, -1.0, 0.5), a=(0.2, 0.1, -0.3))
    out = with_drag_feed_forward(sp, 1.0)
    assert np.allclose(out.acceleration_ned_m_s2, [3.2, -0.9, -0.3])  # horizontal only
    assert np.allclose(out.velocity_ned_m_s, sp.velocity_ned_m_s)
    assert np.allclose(out.position_ned_m, sp.position_ned_m)
    assert with_drag_feed_forward(sp, 0.0) is sp
    # On a clamped setpoint: within the acceleration limit plus drag x the speed limit.
    clamped, _ = clamp_vehicle_setpoint(
        setpoint(v=(9.0, 9.0, 0.0), a=(9.0, 9.0, 0.0)), LIMITS, np.zeros(3), []
    )
    assert clamped is not None
    fed = with_drag_feed_forward(clamped, 1.0)
    bound = LIMITS.max_acceleration_m_s2 + 1.0 * LIMITS.max_speed_m_s
    assert np.linalg.norm(fed.acceleration_ned_m_s2[:2]) <= bound + 1e-9
    assert np.all(np.isfinite(fed.acceleration_ned_m_s2))
