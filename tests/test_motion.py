"""Vehicle-motion metrics of a flight log (cinepilot.evaluation.motion)."""

from __future__ import annotations

from cinepilot.evaluation.motion import motion_metrics


def _state(t: float) -> dict[str, object]:
    return {
        "stamp_s": t,
        "armed": True,
        "airborne": True,
        "mode": "guided",
        "position_ned_m": [0.0, 0.0, -5.0],
        "velocity_ned_m_s": [0.0, 0.0, 0.0],
        "attitude_rpy_rad": [0.0, 0.0, 0.0],
        "camera_rpy_rad": [0.0, 0.0, 0.0],
    }


def test_acceleration_at_its_per_axis_limit_counts_the_vertical_bound() -> None:
    states = [(0.1 * i, _state(0.1 * i)) for i in range(10)]
    sent = [
        [0.0, 0.0, 1.0],  # at the vertical bound (1.0), far below the horizontal (1.5)
        [1.5, 0.0, 0.0],  # at the north bound
        [1.1, 1.1, 0.0],  # horizontal norm 1.56 > 1.5
        [0.5, -0.5, 0.5],  # inside
    ]
    setpoints = [(0.1 * i, {"acceleration_ned_m_s2": a}) for i, a in enumerate(sent)]
    m = motion_metrics(states, setpoints, 0.0, 1.0, (1.5, 1.5, 1.0), (1.0, 30.0), 60.0)
    assert m["accel_at_limit_fraction"] == 0.75


def test_the_drag_feed_forward_is_not_counted_against_the_acceleration_limit() -> None:
    # A setpoint holding 3 m/s against a drag of 1 /s sends 3 m/s^2 of thrust with a plan
    # acceleration of 0: not at the 1.5 m/s^2 limit. 3.5 north (0.5 planned) is inside
    # too; 4.6 north at 3 m/s (1.6 planned) is over it.
    states = [(0.1 * i, _state(0.1 * i)) for i in range(10)]
    sent = [([3.0, 0.0, 0.0], [3.0, 0.0, 0.0]), ([3.5, 0.0, 0.0], [3.0, 0.0, 0.0]),
            ([4.6, 0.0, 0.0], [3.0, 0.0, 0.0]), ([0.0, -2.0, 0.0], [0.0, -2.0, 0.0])]  # fmt: skip
    setpoints = [
        (0.1 * i, {"acceleration_ned_m_s2": a, "velocity_ned_m_s": v})
        for i, (a, v) in enumerate(sent)
    ]
    m = motion_metrics(states, setpoints, 0.0, 1.0, (1.5, 1.5, 1.0), (1.0, 30.0), 60.0,
                       drag_1_s=1.0)  # fmt: skip
    assert m["accel_at_limit_fraction"] == 0.25
    plain = motion_metrics(states, setpoints, 0.0, 1.0, (1.5, 1.5, 1.0), (1.0, 30.0), 60.0)
    assert plain["accel_at_limit_fraction"] == 1.0
