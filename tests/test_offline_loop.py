"""The daemon's own tick and command path in simulated time (cinepilot.evaluation.offline).

Not the model-closed loop of test_closed_loop: the plant is the mock vehicle's physics,
the lens simulator and the park scene, the controller is the daemon's TickController, and
each plan takes effect when its solve would have finished.
"""

from __future__ import annotations

import math

import pytest

from cinepilot.config.loader import load_config
from cinepilot.config.shipped import shipped_config_path
from cinepilot.control.commands import GimbalCommand
from cinepilot.evaluation.metrics import sequence_metrics
from cinepilot.evaluation.offline import (
    find_sequence,
    fly,
    gimbal_body_targets,
    link_gimbal_targets,
    script_window,
    sequence_window,
    step_mount,
)
from sitl import physics

#: seq. 5 (the cowboy shot) image error bound, px, over its second half. Measured on
#: sim.toml, seed 0, the whole script in one flight, fixed latencies of 0 / 20 / 50 ms:
#: ArduPilot's servo mount and copter 11.4 / 11.8 / 12.6 px; PX4's gimbal output and its
#: dragging copter (sitl.physics.PX4_SIH_COPTER) with the drag feed-forward `cinepilot sim`
#: sets, 14.2 / 15.1 / 17.2 px. (Before the follower aimed each held gimbal command half a
#: stream period ahead and this loop ticked at the daemon's phase: 18.0 / 18.6 / 19.7 and
#: 23.0 / 24.0 / 25.8; while the mock's PX4 gimbal slewed 25.0 / 25.4 / 26.2; without the
#: drag feed-forward 103-140 px: the camera reaches the
#: cowboy framing 3 s late). (When this loop slewed the gimbal for both flavours, the
#: flight had two outcomes that a 10 ms change of latency switched between, the camera 8 m
#: or 25 m off its distance: 24-42 px.) 50 px is above all of them, so a change elsewhere
#: that flips the outcome does not fail this; a gimbal law that loses the woman is far
#: above (rates alone, with no angle feedback: 771 px here; the issue saw 87-277 px in
#: `cinepilot sim`), and so is a PX4 copter flown without the drag feed-forward.
SEQ5_IMAGE_BOUND_PX = 50.0


def flavour_config(flavour):
    """sim.toml flown on a flavour's mock as `cinepilot sim --autopilot FLAVOUR` flies it:
    PX4's copter drags, and the config says so (vehicle.drag_1_s)."""
    config = load_config(shipped_config_path("sim"))
    drag = physics.PX4_SIH_COPTER.drag_1_s if flavour == "px4" else 0.0
    return config.model_copy(update={"vehicle": config.vehicle.model_copy(
        update={"autopilot": flavour, "drag_1_s": drag})})  # fmt: skip


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_seq5_cowboy_shot_with_each_flavours_gimbal_law(flavour):
    config = flavour_config(flavour)
    # A fixed latency (the solver's typical time here) and a budget no solve reaches make
    # the flight repeatable: the bound is not a timing assertion.
    log = fly(config, "cinempc", *script_window(config), start="takeoff", latency_s=0.02,
              time_budget_s=10.0, gimbal_law=flavour)  # fmt: skip
    start, end = sequence_window(config, find_sequence(config, 5))
    m = sequence_metrics(log, config.camera_model(), start, end)
    assert m.image_rmse_px is not None
    assert m.image_rmse_px <= SEQ5_IMAGE_BOUND_PX, m
    assert log.solve_failures == 0
    whole = sequence_metrics(log, config.camera_model(), 0.0, end)
    assert whole.min_target_distance_m >= config.mpc_settings().safety.min_target_distance_m


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_gimbal_law_drives_the_camera_to_the_commanded_attitude(flavour):
    # The plan's camera attitude (earth frame) against a gimbal that starts elsewhere,
    # on a vehicle that keeps yawing: the mock's gimbal ends on the commanded attitude.
    command = GimbalCommand(0.0, pitch_rad=-0.4, yaw_rad=2.0, pitch_rate_rad_s=0.0,
                            yaw_rate_rad_s=0.0)  # fmt: skip
    pitch, yaw_earth = link_gimbal_targets(command, flavour)
    gimbal = physics.GimbalState(pitch_rad=0.1, yaw_rad=-0.5)
    limits = physics.GimbalLimits()
    vehicle_yaw, dt = 1.0, 0.01
    for _ in range(300):
        vehicle_yaw += 0.2 * dt
        p, y = gimbal_body_targets(pitch, yaw_earth, vehicle_yaw)
        gimbal = step_mount(gimbal, p, y, limits, dt, flavour)
        camera_yaw = math.remainder(vehicle_yaw + gimbal.yaw_rad - 2.0, 2.0 * math.pi)
        # ArduPilot's servo mount and PX4's gimbal output are on their targets at once,
        # the vehicle's turn taken off the earth-frame yaw (as both firmwares report it).
        assert gimbal.pitch_rad == pytest.approx(-0.4)
        assert abs(camera_yaw) < 1e-9


def test_servo_demand_takes_angle_targets_at_once_and_keeps_rate_axes():
    # The offline loop and the mock ArduPilot's report (tested against the link in
    # test_vehicle_link) share physics.servo_demand: angle targets demanded at once and
    # clamped to the mount's range; an axis with only a rate target keeps the state.
    limits = physics.GimbalLimits()
    state = physics.GimbalState(pitch_rad=-0.2, yaw_rad=0.3)
    far = physics.AxisTarget(angle_rad=-3.0)
    tilt, pan = physics.servo_demand(state, far, physics.AxisTarget(angle_rad=0.5), limits)
    assert (tilt, pan) == (limits.pitch_min_rad, 0.5)
    rate_only = physics.AxisTarget(rate_rad_s=0.4)
    assert physics.servo_demand(state, rate_only, rate_only, limits) == (-0.2, 0.3)


def test_no_gimbal_law_for_an_unknown_autopilot():
    command = GimbalCommand(0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        link_gimbal_targets(command, "inav")  # type: ignore[arg-type]
