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
