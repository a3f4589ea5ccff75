"""`cinepilot evaluate`: the paper's experiment offline, against the ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cinepilot.cli import main
from cinepilot.config.loader import load_config
from cinepilot.config.shipped import shipped_config_path
from cinepilot.evaluation.offline import find_sequence, fly, sequence_window


@pytest.fixture(scope="module")
def seq3(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    return out, out / "result.json"


def test_seq3_cinempc_beats_the_baseline_on_focus(tmp_path, capsys):
    # Issue 5's targets are the paper's protocol: the sequence flown on its own. (Flown
    # after seq. 1-2 of paper.toml, the camera arrives 30 m from the man and the focus
    # ring, at 5 m/s, is seconds late: see issue 11.)
    args = ["evaluate", "--sequences", "3", "--each-alone", "--json", "--out", str(tmp_path)]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    seq = result["sequences"]["seq3"]
    cine, base = seq["cinempc"], seq["baseline"]
    keys = {
        "focus_near_rmse_m", "focus_far_rmse_m", "image_rmse_px", "rotation_error_final",
        "distance_rmse_m", "min_target_distance_m", "track_rmse_m", "raw_track_rmse_m",
        "solve_p99_ms", "solve_failures",
    }  # fmt: skip
    assert keys <= set(cine) and keys <= set(base)
    # Issue 5's targets for seq. 3, measured against the truth.
    assert cine["focus_near_rmse_m"] <= 0.3
    assert cine["focus_far_rmse_m"] <= 0.5
    assert base["focus_near_rmse_m"] >= 3 * cine["focus_near_rmse_m"]
    assert base["focus_far_rmse_m"] >= 3 * cine["focus_far_rmse_m"]
    assert cine["solve_failures"] == 0
    assert cine["min_target_distance_m"] >= 2.0
    assert cine["track_rmse_m"] <= 0.5 * cine["raw_track_rmse_m"]
    # The paper's seq. 3 plots and frames CineMPC beside the baseline.
    names = {p.name for p in tmp_path.iterdir()}
    assert "seq3_depth_of_field.png" in names
    assert "seq3_contact_sheet.png" in names
    assert any(n.startswith("seq3_frame") for n in names)


def test_offline_flights_are_repeatable():
    config = load_config(shipped_config_path("paper"))
    # The measured solve latency (the default) differs from run to run; with a fixed
    # latency and a budget no solve reaches, everything else is seeded.
    a = fly(config, "cinempc", 30.0, 33.0, seed=4, latency_s=0.02, time_budget_s=10.0)
    b = fly(config, "cinempc", 30.0, 33.0, seed=4, latency_s=0.02, time_budget_s=10.0)
    assert len(a.ticks) == len(b.ticks) > 5
    for ta, tb in zip(a.ticks, b.ticks, strict=True):
        assert np.array_equal(ta.camera_ned_m, tb.camera_ned_m)
        assert ta.focal_length_mm == tb.focal_length_mm


def test_baseline_keeps_the_preset_lens():
    config = load_config(shipped_config_path("paper"))
    log = fly(config, "baseline", 30.0, 33.0, seed=1)
    for tick in log.ticks:
        assert tick.focal_length_mm == pytest.approx(35.0)
        assert tick.focus_distance_m == pytest.approx(5.0)
        assert tick.f_number == pytest.approx(4.0)


def test_sequences_are_found_by_name():
    config = load_config(shipped_config_path("paper"))
    start, end = sequence_window(config, find_sequence(config, 5))
    assert (start, end) == (60.0, 75.0)
    with pytest.raises(KeyError):
        find_sequence(config, 9)


def test_evaluate_flies_the_whole_script_in_one_flight_by_default(tmp_path, capsys):
    args = ["evaluate", "-c", "sim", "--sequences", "5", "--json", "--no-frames",
            "--out", str(tmp_path)]  # fmt: skip
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    # sim.toml's script: seq. 2, 3 and 5, 15 s each, flown from the take-off hover.
    assert result["flown"] == {"each_alone": False, "t_start_s": 0.0, "t_end_s": 45.0,
                               "latency": "measured"}  # fmt: skip
    assert set(result["sequences"]) == {"seq5"}
    assert set(result["sequences"]["seq5"]) == {"cinempc", "baseline"}
    assert result["sequences"]["seq5"]["cinempc"]["solve_failures"] == 0


def test_a_fixed_latency_makes_the_evaluation_repeat(tmp_path, capsys):
    # The measured solve time moves with the machine; --latency-ms fixes it, and the same
    # config and seed fly the same flight (everything but the solve times themselves).
    def run() -> dict:
        args = ["evaluate", "--sequences", "2", "--each-alone", "--latency-ms", "20", "--json",
                "--no-frames", "--out", str(tmp_path)]  # fmt: skip
        assert main(args) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["flown"]["latency"] == "20 ms"
        return {
            c: {k: v for k, v in m.items() if k != "solve_p99_ms"}
            for c, m in result["sequences"]["seq2"].items()
        }

    assert run() == run()
    with pytest.raises(SystemExit):
        main(["evaluate", "--latency-ms", "-5"])
