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
)
from sitl import physics

#: seq. 5 (the cowboy shot) image error bound, px, over its second half. Measured on
#: sim.toml, seed 0, the whole script in one flight: 31.4 px with 20 ms (this test); the
#: flight has two outcomes that a 10 ms change of latency switches between (the camera
#: 8 m or 25 m off its distance): 24-42 px over fixed latencies of 0-100 ms, 27-41 px with
#: the measured one. 50 px is above both, so a change elsewhere that flips the outcome
#: does not fail this; a gimbal law that loses the woman is far above (rates alone, with
#: no angle feedback: 771 px here; the issue saw 87-277 px in `cinepilot sim`).
SEQ5_IMAGE_BOUND_PX = 50.0


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_seq5_cowboy_shot_with_each_flavours_gimbal_law(flavour):
    config = load_config(shipped_config_path("sim"))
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
        gimbal = physics.step_gimbal(gimbal, p, y, limits, dt)
    assert gimbal.pitch_rad == pytest.approx(-0.4, abs=1e-3)
    camera_yaw = math.remainder(vehicle_yaw + gimbal.yaw_rad - 2.0, 2.0 * math.pi)
    # An angle loop with a moving base lags by rate / gain: 0.2 rad/s / 5 1/s.
    assert abs(camera_yaw) <= 0.2 / limits.kp_angle_1_s + 1e-3


def test_no_gimbal_law_for_an_unknown_autopilot():
    command = GimbalCommand(0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        link_gimbal_targets(command, "inav")  # type: ignore[arg-type]
