"""The config file: shipped configs, the typed objects built from them, and every error.

Invalid configs are derived from the shipped ``paper.toml`` by one textual edit each and
run through ``cinepilot check`` (``cinepilot.cli.main``), which must exit 2 and name the
key path, the value found and what is allowed.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from cinepilot.cli import main
from cinepilot.config import ConfigError, ConfigIssue, load_config, parse_config
from cinepilot.config.shipped import (
    SHIPPED_CONFIG_NAMES,
    ShippedConfigNotFoundError,
    package_configs_dir,
    package_copy_differences,
    repo_configs_dir,
    shipped_config_names,
    shipped_config_path,
)
from cinepilot.control.settings import Bounds, LensLimits, MpcSettings, SafetyLimits
from cinepilot.core.camera import CameraModel
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.shots.script import DeepFocus, RelativeFocus

REPO = Path(__file__).resolve().parents[1]
PAPER = (REPO / "configs" / "paper.toml").read_text()


def run_check(path: Path | str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["check", "-c", str(path)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def edit(text: str, old: str, new: str, count: int = 1) -> str:
    """Replace ``old`` (which must be there, so an edit can never silently do nothing)."""
    assert old in text, f"test edit target not found: {old!r}"
    return text.replace(old, new, count)


# --- shipped configs ---------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED_CONFIG_NAMES)
def test_every_shipped_config_validates(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = shipped_config_path(name)
    config = load_config(path)
    code, out, err = run_check(path, capsys)
    assert code == 0, err
    assert err == ""
    assert "is valid" in out
    for seq in config.shot_script().sequences:
        assert f"] {seq.name}: " in out
    # The objects the rest of the program uses build from every shipped config.
    assert isinstance(config.mpc_settings(), MpcSettings)
    assert isinstance(config.camera_model(), CameraModel)
    assert isinstance(config.to_tracker_settings(), TrackerSettings)


def test_shipped_names_and_paths() -> None:
    assert set(SHIPPED_CONFIG_NAMES) <= set(shipped_config_names())
    repo = repo_configs_dir()
    assert repo == REPO / "configs"
    # In a checkout, the checkout's file wins over the package copy.
    assert shipped_config_path("paper") == repo / "paper.toml"
    assert shipped_config_path("paper.toml") == repo / "paper.toml"
    with pytest.raises(ShippedConfigNotFoundError, match="sim"):
        shipped_config_path("no_such_config")


def test_package_copy_is_identical_to_configs_folder() -> None:
    # Fix with: python -m cinepilot.config.shipped
    assert package_copy_differences() == []
    for name in SHIPPED_CONFIG_NAMES:
        packaged = package_configs_dir() / f"{name}.toml"
        assert packaged.read_bytes() == (REPO / "configs" / f"{name}.toml").read_bytes()


def test_check_accepts_a_shipped_config_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_check("sim", capsys)
    assert code == 0
    assert "seq2_high_angle" in out


def test_sim_config_is_loopback_only_and_flies_the_paper_demo() -> None:
    text = (REPO / "configs" / "sim.toml").read_text()
    assert "0.0.0.0" not in text
    config = load_config(REPO / "configs" / "sim.toml")
    assert config.vehicle.connection.startswith("udpin:127.0.0.1:")
    assert config.zenoh.listen and all(e.startswith("tcp/127.0.0.1:") for e in config.zenoh.listen)
    assert all(e.startswith("tcp/127.0.0.1:") for e in config.zenoh.connect)
    assert config.zenoh.multicast_scouting is False
    assert config.zenoh.config_file is None
    assert config.vehicle.allow_arming and config.vehicle.allow_takeoff
    names = [s.name for s in config.shot_script().sequences]
    assert names == ["seq2_high_angle", "seq3_depth_of_field", "seq5_cowboy"]


def test_sim_sequences_are_the_papers() -> None:
    sim = load_config(REPO / "configs" / "sim.toml").shot_script()
    paper = load_config(REPO / "configs" / "paper.toml").shot_script()
    for seq in sim.sequences:
        twin = next(s for s in paper.sequences if s.name == seq.name)
        assert seq.focus == twin.focus
        assert seq.targets == twin.targets
        assert seq.duration_s == twin.duration_s


@pytest.mark.parametrize(("name", "autopilot"), [("ardupilot", "ardupilot"), ("px4", "px4")])
def test_real_vehicle_examples(name: str, autopilot: str) -> None:
    path = REPO / "configs" / f"{name}.toml"
    text = path.read_text()
    config = load_config(path)
    assert config.vehicle.autopilot == autopilot
    assert not (
        config.vehicle.allow_arming
        or config.vehicle.allow_takeoff
        or config.vehicle.allow_mode_change
    )
    # Both kinds of link are shown: one active, the other as a commented alternative.
    assert "/dev/ttyAMA0" in text and "921600" in text
    assert "udpin:127.0.0.1:14550" in text
    assert "0.0.0.0" not in text.replace("(never 0.0.0.0)", "")
    # Every safety limit is explained by a comment right above it.
    lines = text.splitlines()
    start = lines.index("[safety]")
    end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("["))
    keys = [i for i in range(start + 1, end) if re.match(r"^[a-z0-9_]+ = ", lines[i])]
    assert len(keys) == 13
    for i in keys:
        prev = lines[i - 1]
        above_is_comment = prev.startswith("#") or re.match(r"^[a-z0-9_]+ = ", prev) is not None
        assert above_is_comment, f"{lines[i]!r} has no comment above it"
    commented = [i for i in keys if lines[i - 1].startswith("#")]
    assert len(commented) >= 8


# --- the paper config, value by value -------------------------------------------------


def test_paper_config_camera_and_controller_settings() -> None:
    config = load_config(REPO / "configs" / "paper.toml")
    camera = config.camera_model()
    assert camera == CameraModel(960, 540, 23.76, 13.365, 0.03)
    assert camera.pixels_per_mm == pytest.approx(40.404, abs=1e-3)
    settings = config.mpc_settings()
    assert settings.dt_s == 0.3
    assert settings.horizon == 5
    assert settings.solver == "fatrop"
    assert settings.max_targets == 2
    # Seq. 4's long shot (head top, feet) and seq. 5's nose of the man overlap in the blend.
    assert settings.max_points_per_target == 3
    assert settings.lens == LensLimits(
        focal_length_mm=Bounds(20.0, 300.0),
        focus_distance_m=Bounds(1.0, 100.0),
        f_number=Bounds(1.4, 22.0),
        focal_rate_mm_s=20.0,
        focus_rate_m_s=5.0,
        f_number_rate_1_s=6.0,
    )
    assert settings.safety == SafetyLimits(
        max_speed_m_s=5.0,
        max_acceleration_m_s2=3.0,
        max_gimbal_rate_rad_s=1.0,
        gimbal_pitch_rad=Bounds(-1.52, 0.5),
        max_camera_roll_rad=0.1,
        min_target_distance_m=2.0,
        altitude_m=Bounds(1.0, 30.0),
        geofence_radius_m=60.0,
    )
    assert config.key_prefix() == "cinepilot/sim"
    tracker = config.to_tracker_settings()
    assert tracker.position_std_m == 0.04
    assert tracker.heading_std_rad == 0.01
    assert tracker.body_points_for("man")["nose"] == (0.10, 0.0, -1.65)
    assert dict(tracker.body_points_frd_m) == {}


def test_paper_sequences_carry_table_one() -> None:
    script = load_config(REPO / "configs" / "paper.toml").shot_script()
    seq = {s.name: s for s in script.sequences}
    s2, s3, s5 = seq["seq2_high_angle"], seq["seq3_depth_of_field"], seq["seq5_cowboy"]
    # seq. 2: w_Dn 10, w_Df 0, w_im 1 (man) 0 (woman), w_R 10000 (man) 0 (woman).
    assert s2.focus is not None and (s2.focus.near_weight, s2.focus.far_weight) == (10.0, 0.0)
    man2 = s2.target("man")
    assert man2 is not None and s2.target("woman") is None
    assert (man2.image_weight, man2.rotation_weight) == (1.0, 10000.0)
    assert man2.relative_yaw_rad == pytest.approx(-math.pi / 2)
    assert man2.relative_pitch_rad == -0.3
    assert (man2.distance_m, man2.distance_weight) == (5.0, 1.0)
    # seq. 3: 50, 50, 1, 0, 5000, 0 and D*n = d - 2.5, D*f = d + 1.
    assert s3.focus is not None and (s3.focus.near_weight, s3.focus.far_weight) == (50.0, 50.0)
    assert s3.focus.objective == RelativeFocus("man", -2.5, 1.0)
    man3 = s3.target("man")
    assert man3 is not None and s3.target("woman") is None
    assert (man3.image_weight, man3.rotation_weight) == (1.0, 5000.0)
    # seq. 5: 10, 10, 2, 2, 2500, 2500; the cowboy composition.
    assert s5.focus is not None and (s5.focus.near_weight, s5.focus.far_weight) == (10.0, 10.0)
    assert isinstance(s5.focus.objective, DeepFocus)
    woman5, man5 = s5.target("woman"), s5.target("man")
    assert woman5 is not None and man5 is not None
    for shot in (woman5, man5):
        assert (shot.image_weight, shot.rotation_weight) == (2.0, 2500.0)
        assert (shot.distance_m, shot.distance_weight) == (5.0, 1.0)
    woman_points = {p.point_name: (p.x, p.y) for p in woman5.points}
    assert woman_points["nose"] == pytest.approx((2 / 3, 1 / 3))
    assert woman_points["knees"] == pytest.approx((2 / 3, 2 / 3))
    assert {p.point_name: (p.x, p.y) for p in man5.points}["nose"] == pytest.approx((1 / 3, 1 / 3))
    # Seven sequences, contiguous, 15 s each.
    assert [s.start_s for s in script.sequences] == [15.0 * i for i in range(7)]
    assert script.end_s == 105.0


# --- smaller behaviours ------------------------------------------------------------------


def test_key_prefix_explicit() -> None:
    text = edit(
        PAPER, "multicast_scouting = false", 'multicast_scouting = false\nkey_prefix = "a/b"'
    )
    assert parse_config(text).key_prefix() == "a/b"


@pytest.mark.parametrize(
    ("connection", "expected"),
    [
        ("udpin:127.0.0.1:14550", "udpin://127.0.0.1:14550"),
        ("udp:127.0.0.1:14550", "udpin://127.0.0.1:14550"),
        ("udpout:10.0.0.2:14550", "udpout://10.0.0.2:14550"),
        ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("/dev/ttyAMA0", "serial:///dev/ttyAMA0:921600"),
    ],
)
def test_mavsdk_address(connection: str, expected: str) -> None:
    text = edit(PAPER, 'connection = "udpin:127.0.0.1:14550"', f'connection = "{connection}"')
    text = edit(text, 'backend = "pymavlink"', 'backend = "mavsdk"')
    assert parse_config(text).vehicle.mavsdk_address() == expected


def test_relative_files_resolve_against_the_config_folder(tmp_path: Path) -> None:
    (tmp_path / "keys").mkdir()
    (tmp_path / "keys" / "signing.key").write_bytes(b"k" * 32)
    text = edit(
        PAPER, "component_id = 191", 'component_id = 191\nsigning_key_file = "keys/signing.key"'
    )
    path = tmp_path / "cfg.toml"
    path.write_text(text)
    assert load_config(path).vehicle.signing_key_file == tmp_path / "keys" / "signing.key"


def test_replace_shots_revalidates_and_keeps_mpc_slots() -> None:
    config = load_config(REPO / "configs" / "paper.toml")
    one = {
        "sequences": [
            {"name": "close", "targets": {"man": {"presets": ["close_up", "front"]}}},
        ]
    }
    replaced = config.replace_shots(one)
    assert [s.name for s in replaced.shot_script().sequences] == ["close"]
    assert replaced.mpc_settings() == config.mpc_settings()
    # Four points of one target do not fit the three slots the running MPC was built with.
    three = {
        "sequences": [
            {
                "name": "many",
                "targets": {
                    "man": {
                        "composition": {
                            "nose": [0.5, 0.3],
                            "knees": [0.5, 0.7],
                            "feet": [0.5, 0.9],
                            "head_top": [0.5, 0.1],
                        }
                    }
                },
            }
        ]
    }
    with pytest.raises(ConfigError) as info:
        config.replace_shots(three)
    assert [i.path for i in info.value.issues] == ["mpc.max_points_per_target"]
    with pytest.raises(ConfigError) as info:
        config.replace_shots({"sequences": [{"name": "x", "targets": {"bob": {}}}]})
    assert info.value.issues[0].path == "shots.sequences[0].targets.bob"


def test_config_error_lists_every_issue() -> None:
    text = edit(PAPER, "dt_s = 0.3", 'dt_s = "fast"')
    text = edit(
        text, "focal_length_range_mm = [20.0, 300.0]", "focal_length_range_mm = [300.0, 20.0]"
    )
    text = edit(text, "near_offset_m = -2.5", "near_offset_m = -2.5\nnear_ofset_m = 1.0")
    with pytest.raises(ConfigError) as info:
        parse_config(text, source="x.toml")
    error = info.value
    assert isinstance(error, ValueError)
    assert {i.path for i in error.issues} == {
        "mpc.dt_s",
        "lens.focal_length_range_mm",
        "shots.sequences[2].focus.near_ofset_m",
    }
    assert all(isinstance(i, ConfigIssue) and i.message for i in error.issues)
    assert "x.toml: 3 issues" in str(error)


def test_cross_table_issues_are_all_reported_together() -> None:
    text = edit(PAPER, "start_s = 45.0", "start_s = 44.0")
    text = edit(text, 'presets = ["long", "front"]', 'presets = ["long", "frnt"]')
    text = edit(text, 'to_target = "woman"', 'to_target = "wman"')
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    paths = [i.path for i in info.value.issues]
    assert "shots.sequences[3].start_s" in paths
    assert "shots.sequences[3].targets.man.presets[1]" in paths
    assert "shots.sequences[5].focus.to_target" in paths


def test_check_command_module_imports_light() -> None:
    # `cinepilot --help` imports every command module; check's must not pull in CasADi.
    code = (
        "import sys, cinepilot.config.check; "
        "sys.exit(int(any(m in sys.modules for m in ('casadi', 'numpy', 'pydantic'))))"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_missing_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_check(tmp_path / "nope.toml", capsys)
    assert code == 2
    assert "(file) = " in err and "no such file" in err
    assert out == ""


# --- invalid configs through `cinepilot check` ----------------------------------------


@dataclass(frozen=True)
class Bad:
    """One broken config: how to break paper.toml, and what check must say."""

    id: str
    make: Callable[[Path], str]
    path: str
    value: str
    message: str


def _text(old: str, new: str) -> Callable[[Path], str]:
    return lambda _dir: edit(PAPER, old, new)


def _zenoh_file_and_endpoints(folder: Path) -> str:
    (folder / "zenoh.json5").write_text("{}")
    return edit(
        PAPER,
        "multicast_scouting = false",
        'multicast_scouting = false\nconfig_file = "zenoh.json5"',
    )


BAD = [
    Bad("wrong type", _text("dt_s = 0.3", 'dt_s = "fast"'), "mpc.dt_s", "'fast'", "valid number"),
    Bad(
        "out of range",
        _text("dt_s = 0.3", "dt_s = 5.0"),
        "mpc.dt_s",
        "5.0",
        "less than or equal to 2",
    ),
    Bad("not finite", _text("dt_s = 0.3", "dt_s = nan"), "mpc.dt_s", "nan", "finite number"),
    Bad(
        "unknown key",
        _text('solver = "fatrop"', 'solver = "fatrop"\ndt = 0.3'),
        "mpc.dt",
        "0.3",
        "unknown key; did you mean 'dt_s'?",
    ),
    Bad(
        "unknown table",
        _text("[camera]\n", "[camra]\n"),
        "camra",
        "{width_px = 960",
        "unknown key; did you mean 'camera'?",
    ),
    Bad(
        "missing key",
        _text('connection = "udpin:127.0.0.1:14550"\n', ""),
        "vehicle.connection",
        "(missing)",
        "required key missing: add connection",
    ),
    Bad(
        "bad literal",
        _text('backend = "pymavlink"', 'backend = "mavproxy"'),
        "vehicle.backend",
        "'mavproxy'",
        "'pymavlink' or 'mavsdk'",
    ),
    Bad(
        "bool as string",
        _text("allow_arming = true", 'allow_arming = "yes"'),
        "vehicle.allow_arming",
        "'yes'",
        "valid boolean",
    ),
    Bad(
        "bad MAVLink connection",
        _text('connection = "udpin:127.0.0.1:14550"', 'connection = "127.0.0.1:14550"'),
        "vehicle.connection",
        "'127.0.0.1:14550'",
        "udpin:127.0.0.1:14550",
    ),
    Bad(
        "signing key missing",
        _text("component_id = 191", 'component_id = 191\nsigning_key_file = "missing.key"'),
        "vehicle.signing_key_file",
        "'missing.key'",
        "does not exist",
    ),
    Bad(
        "bad zenoh endpoint",
        _text('listen = ["tcp/127.0.0.1:17447"]', 'listen = ["tcp/127.0.0.1"]'),
        "zenoh.listen",
        "['tcp/127.0.0.1']",
        "not a Zenoh endpoint",
    ),
    Bad(
        "zenoh file and endpoints",
        _zenoh_file_and_endpoints,
        "zenoh.listen",
        "['tcp/127.0.0.1:17447']",
        "either config_file or listen/connect",
    ),
    Bad(
        "swapped sensor sides",
        _text(
            "sensor_width_mm = 23.76\nsensor_height_mm = 13.365",
            "sensor_width_mm = 13.365\nsensor_height_mm = 23.76",
        ),
        "camera.sensor_height_mm",
        "23.76",
        "pixels are not square",
    ),
    Bad(
        "lens range inverted",
        _text("focal_length_range_mm = [20.0, 300.0]", "focal_length_range_mm = [300.0, 20.0]"),
        "lens.focal_length_range_mm",
        "[300.0, 20.0]",
        "range inverted: write [minimum, maximum], i.e. [20, 300] mm",
    ),
    Bad(
        "fixed lens not pinned",
        _text('backend = "zenoh"', 'backend = "none"'),
        "lens.backend",
        "'none'",
        "pin focal_length_range_mm",
    ),
    Bad(
        "time budget over dt",
        _text('solver = "fatrop"', 'solver = "fatrop"\ntime_budget_s = 0.5'),
        "mpc.time_budget_s",
        "0.5",
        "must not exceed dt_s",
    ),
    Bad(
        "slots below the script's need",
        _text('solver = "fatrop"', 'solver = "fatrop"\nmax_points_per_target = 1'),
        "mpc.max_points_per_target",
        "1",
        "set at least 3",
    ),
    Bad(
        "ceiling below floor",
        _text("altitude_ceiling_m = 30.0", "altitude_ceiling_m = 0.5"),
        "safety.altitude_ceiling_m",
        "0.5",
        "must exceed altitude_floor_m",
    ),
    Bad(
        "duplicate target id",
        _text('id = "woman"', 'id = "man"'),
        "targets[1].id",
        "'man'",
        "must be unique",
    ),
    Bad(
        "shot names a missing target",
        _text(
            "[shots.sequences.targets.woman]\ncomposition = { nose = [0.6666666666666666, 0.4] }",
            "[shots.sequences.targets.bob]\ncomposition = { nose = [0.6666666666666666, 0.4] }",
        ),
        "shots.sequences[5].targets.bob",
        "'bob'",
        "no target 'bob' is defined",
    ),
    Bad(
        "focus names a missing target",
        _text('to_target = "woman"', 'to_target = "wman"'),
        "shots.sequences[5].focus.to_target",
        "'wman'",
        "did you mean 'woman'?",
    ),
    Bad(
        "overlapping sequences",
        _text("start_s = 45.0", "start_s = 44.0"),
        "shots.sequences[3].start_s",
        "44.0",
        "overlaps shots.sequences[2] ('seq3_depth_of_field'), which runs until 45 s",
    ),
    Bad(
        "gap between sequences",
        _text("start_s = 45.0", "start_s = 46.0"),
        "shots.sequences[3].start_s",
        "46.0",
        "leaves a gap",
    ),
    Bad(
        "first sequence late",
        _text("start_s = 0.0", "start_s = 5.0"),
        "shots.sequences[0].start_s",
        "5.0",
        "must start at 0 s",
    ),
    Bad(
        "negative duration",
        _text("duration_s = 15.0", "duration_s = -15.0"),
        "shots.sequences[0].duration_s",
        "-15.0",
        "greater than 0",
    ),
    Bad(
        "blend longer than a sequence",
        _text("blend_s = 2.0", "blend_s = 20.0"),
        "shots.blend_s",
        "20.0",
        "blend longer than sequences 1 (15 s), 2 (15 s)",
    ),
    Bad(
        "composition outside the image",
        _text("composition = { nose = [0.5, 0.5] }   #", "composition = { nose = [1.5, 0.5] }   #"),
        "shots.sequences[1].targets.man.composition.nose[0]",
        "1.5",
        "less than or equal to 1 (composition: body point -> [x, y] image position",
    ),
    Bad(
        "unknown body point",
        _text(
            "composition = { nose = [0.5, 0.5] }   #", "composition = { elbow = [0.5, 0.5] }   #"
        ),
        "shots.sequences[1].targets.man.composition.elbow",
        "[0.5, 0.5]",
        "target 'man' has no body point 'elbow'",
    ),
    Bad(
        "unknown preset",
        _text('presets = ["long", "front"]', 'presets = ["long", "frnt"]'),
        "shots.sequences[3].targets.man.presets[1]",
        "'frnt'",
        "did you mean 'front'?",
    ),
    Bad(
        "conflicting presets",
        _text('presets = ["long", "front"]', 'presets = ["long", "cowboy"]'),
        "shots.sequences[3].targets.man.presets",
        "['long', 'cowboy']",
        "both set the shot size",
    ),
    Bad(
        "focus limits inverted",
        _text("far_offset_m = 1.0\nnear_weight = 50.0", "far_offset_m = -3.0\nnear_weight = 50.0"),
        "shots.sequences[2].focus.far_offset_m",
        "-3.0",
        "must exceed near_offset_m",
    ),
    Bad(
        "negative weight",
        _text("near_weight = 50.0", "near_weight = -50.0"),
        "shots.sequences[2].focus.near_weight",
        "-50.0",
        "greater than or equal to 0",
    ),
    Bad(
        "unknown focus mode",
        _text('mode = "rack"', 'mode = "racks"'),
        "shots.sequences[5].focus.mode",
        "'racks'",
        "is not one of 'relative', 'isolate', 'deep', 'rack', 'explicit'",
    ),
    Bad(
        "weight with no value",
        _text(
            "distance_m = 5.0\n\n[shots.sequences.targets.woman]",
            "distance_m = 5.0\nrotation_weight = 10.0\n\n[shots.sequences.targets.woman]",
        ),
        "shots.sequences[5].targets.man.rotation_weight",
        "10.0",
        "a weight with nothing to weigh",
    ),
    Bad(
        "distance inside the safety distance",
        _text("distance_m = 20.0", "distance_m = 1.0"),
        "shots.sequences[3].targets.man.distance_m",
        "1.0",
        "below safety.min_target_distance_m (2 m)",
    ),
    Bad(
        "TOML syntax",
        _text("dt_s = 0.3", "dt_s = = 0.3"),
        "(syntax)",
        "(the file)",
        "not valid TOML",
    ),
]


@pytest.mark.parametrize("bad", BAD, ids=[b.id for b in BAD])
def test_invalid_config_is_rejected_by_check(
    bad: Bad, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(bad.make(tmp_path))
    code, out, err = run_check(path, capsys)
    assert code == 2
    assert out == ""
    assert "Traceback" not in err
    line = next((ln for ln in err.splitlines() if ln.strip().startswith(f"{bad.path} = ")), None)
    assert line is not None, f"no issue for {bad.path!r} in:\n{err}"
    assert f"{bad.path} = {bad.value}" in line
    assert bad.message in line


def test_enough_distinct_invalid_configs() -> None:
    assert len({b.path for b in BAD}) >= 15


def test_build_copies_same_named_fields_then_overrides() -> None:
    from cinepilot.config.control import SafetyConfig
    from cinepilot.config.types import Section, build

    @dataclass(frozen=True)
    class Target:
        a: float
        b: float = 2.0
        only_here: str = "default"

    class Table(Section):
        a: float = 1.0
        b: float = 5.0
        only_in_the_file: int = 7

    assert build(Target, Table()) == Target(a=1.0, b=5.0)
    assert build(Target, Table(), b=9.0, only_here="x") == Target(1.0, 9.0, "x")
    # The file's names are the code's: a setting the table has is never left at default.
    safety = SafetyConfig(max_speed_m_s=3.0, max_climb_rate_m_s=1.5)
    limits = safety.safety_limits()
    assert (limits.max_speed_m_s, limits.max_climb_rate_m_s) == (3.0, 1.5)
    assert limits.gimbal_pitch_rad == Bounds(
        safety.gimbal_pitch_min_rad, safety.gimbal_pitch_max_rad
    )
