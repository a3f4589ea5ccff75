"""The daemon's parts alone, on a hand-set clock: inputs, vehicle state, autostart, messages."""

from __future__ import annotations

import asyncio
import json
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np
import pytest

from cinepilot.adapters.autopilot import ARDUPILOT, PX4, AutopilotProfile, AutostartStep
from cinepilot.adapters.vehicle import (
    AttitudeEuler,
    GimbalAttitude,
    LocalPositionNed,
    VehicleTelemetry,
)
from cinepilot.config.loader import load_config
from cinepilot.config.shipped import shipped_config_path
from cinepilot.core.geometry import camera_rotation, rotation_to_rpy
from cinepilot.daemon.autopilot import Autopilot
from cinepilot.daemon.controller import TickController
from cinepilot.daemon.host import DaemonOptions
from cinepilot.daemon.inputs import InputRegistry, Rejected, Route, TargetInput
from cinepilot.daemon.script_run import ScriptRun
from cinepilot.daemon.shared import Shared
from cinepilot.daemon.vehicle_state import VehicleState
from cinepilot.estimation.tracker import TargetTracker
from cinepilot.messages.lens import LensState, MessageError
from cinepilot.messages.plan import PLAN_SCHEMA, PlanMessage, parse_plan
from cinepilot.messages.status import (
    STATUS_SCHEMA,
    CostTerms,
    InputsHealth,
    LinkHealth,
    SolveHealth,
    Status,
    TargetHealth,
    parse_status,
)
from tests.track_messages import track_object

SIM_CONFIG = load_config(shipped_config_path("sim"))
SIM_VEHICLE = SIM_CONFIG.vehicle


@dataclass
class FakeLink:
    telemetry: VehicleTelemetry
    link_alive: bool = True


@dataclass
class FakeHost:
    clock_s: float = 100.0
    link: Any = None
    bus: Any = None
    events: list[tuple[str, str]] = field(default_factory=list)
    logged: list[tuple[str, dict[str, Any]]] = field(default_factory=list)

    def now(self) -> float:
        return self.clock_s

    def event(self, kind: str, text: str) -> None:
        self.events.append((kind, text))

    def log(self, channel: str, payload: dict[str, Any]) -> None:
        self.logged.append((channel, payload))


def shared(host: FakeHost) -> Shared:
    settings = SIM_CONFIG.mpc_settings()
    tracker = TargetTracker(SIM_CONFIG.to_tracker_settings())
    controller = TickController(settings, SIM_CONFIG.camera_model(), SIM_CONFIG.shot_script(),
                                tracker)  # fmt: skip
    state = VehicleState(host, DaemonOptions())
    return Shared(host, controller, state, ScriptRun(controller), Counter())


# ------------------------------------------------------------------------------- inputs
def test_registry_routes_counts_and_logs_rejects_at_powers_of_two() -> None:
    host = FakeHost()
    registry = InputRegistry(host)
    kept: list[float] = []
    told: list[str] = []

    def parse(payload: bytes, _key_id: str | None, _now_s: float) -> float:
        value = float(payload)
        if value < 0.0:
            raise Rejected("negative")
        return value

    registry.register("number", Route("number", parse, lambda v, _t: kept.append(v),
                                      lambda _p, _k, _t, exc: told.append(exc.reason)))  # fmt: skip
    with pytest.raises(ValueError):
        registry.register("number", Route("number", parse, lambda v, _t: None))
    registry.handle("number", None, b"2.5", 1.0)
    for _ in range(5):
        registry.handle("number", None, b"-1", 1.0)
    registry.handle("colour", None, b"red", 1.0)
    assert kept == [2.5] and told == ["negative"] * 5
    assert registry.rejects == {"number:negative": 5, "unknown_key": 1}
    # Logged at the 1st, 2nd and 4th of a reason: rate-limited.
    assert [t for k, t in host.events if k == "reject"] == [
        "number:negative (x1)", "number:negative (x2)", "number:negative (x4)",
        "unknown_key (x1)",
    ]  # fmt: skip


# ------------------------------------------------------------------------ vehicle state
def telemetry(now_s: float, received_s: float) -> VehicleTelemetry:
    return VehicleTelemetry(
        now_s=now_s,
        local_position=LocalPositionNed(received_s, (1.0, 2.0, -5.0), (0.5, 0.0, 0.0)),
        attitude=AttitudeEuler(received_s, 0.0, 0.0, 0.3, 0.0),
        gimbal=GimbalAttitude(received_s, 0, 0.0, -0.4, 0.3, 0.0, True, 0),
    )


def test_snapshot_and_measured_position_only_while_fresh() -> None:
    host = FakeHost()
    state = VehicleState(host, DaemonOptions(state_max_age_s=0.5))
    assert state.snapshot() is None and state.measured_position() is None
    host.link = FakeLink(telemetry(now_s=50.0, received_s=49.8))
    snap = state.snapshot()
    assert snap is not None and snap[1] == host.clock_s
    # Carried forward by its velocity over its age (0.2 s at 0.5 m/s north).
    np.testing.assert_allclose(state.measured_position(), [1.1, 2.0, -5.0], atol=1e-12)
    host.link = FakeLink(telemetry(now_s=50.0, received_s=49.4))
    assert state.snapshot() is None and state.measured_position() is None


def test_lens_falls_back_to_the_last_command_when_lost() -> None:
    host = FakeHost()
    state = VehicleState(host, DaemonOptions(lens_max_age_s=1.0))
    assert state.lens_lost
    state.set_lens(LensState(99.5, 50.0, 8.0, 2.8), host.clock_s)
    assert not state.lens_lost and state.lens_now() == (50.0, 8.0, 2.8)
    host.clock_s = 101.0
    assert state.lens_lost and state.lens_now() == (35.0, 5.0, 4.0)  # the pinned lens


def test_history_is_stamped_on_the_daemon_clock_and_asked_for_the_past() -> None:
    host = FakeHost(clock_s=100.0)
    state = VehicleState(host, DaemonOptions())
    for k in range(6):
        # The link's clock runs 40 s behind the daemon's; each sample is 20 ms old.
        host.clock_s = 100.0 + 0.05 * k
        tel = telemetry(now_s=60.0 + 0.05 * k, received_s=60.0 + 0.05 * k - 0.02)
        tel = VehicleTelemetry(
            now_s=tel.now_s,
            local_position=LocalPositionNed(tel.now_s - 0.02, (float(k), 0.0, -5.0),
                                            (1.0, 0.0, 0.0)),
            attitude=tel.attitude,
            gimbal=GimbalAttitude(tel.now_s - 0.02, 0, 0.0, -0.1 * k, 0.0, 0.0, True, 0),
        )  # fmt: skip
        host.link = FakeLink(tel)
        state.record(host.clock_s)
        state.record(host.clock_s)  # sampled twice between updates: kept once
    state.set_lens(LensState(99.9, 35.0, 5.0, 4.0), host.clock_s)
    state.set_lens(LensState(100.3, 45.0, 5.0, 4.0), host.clock_s)
    assert len(state.history.poses) == 6
    cam = state.camera_at(100.055)  # between the samples stamped 100.03 and 100.08
    assert cam.pose.position_ned_m[0] == pytest.approx(1.5)
    expected = camera_rotation(0.0, -0.15, 0.0)
    np.testing.assert_allclose(cam.gimbal.rotation_ned_optical, expected, atol=1e-9)
    assert rotation_to_rpy(cam.pose.rotation_ned_frd)[2] == pytest.approx(0.3)
    assert cam.lens.focal_length_mm == pytest.approx(35.0 + 10.0 * (0.155 / 0.4))


# ---------------------------------------------------------------------------- autostart
class StepLink:
    """Accepts every flight command and records its order."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.telemetry = VehicleTelemetry(now_s=0.0)

    async def _ok(self, name: str) -> Any:
        self.calls.append(name)
        return type("Accepted", (), {"accepted": True})()

    def set_guided_mode(self) -> Any:
        return self._ok("guided")

    def arm(self) -> Any:
        return self._ok("arm")

    def takeoff(self, altitude_m: float) -> Any:
        return self._ok(f"takeoff {altitude_m:g}")


@pytest.mark.parametrize(
    ("profile", "before", "after"),
    [(ARDUPILOT, ["guided", "arm", "takeoff 5"], []), (PX4, ["arm", "takeoff 5"], ["guided"])],
)
def test_autostart_steps_come_in_the_profiles_order(
    profile: AutopilotProfile, before: list[str], after: list[str]
) -> None:
    host = FakeHost()
    link = StepLink()
    host.link = link
    vehicle = SIM_VEHICLE.model_copy(update={"takeoff_altitude_m": 5.0})
    autopilot = Autopilot(shared(host), vehicle, replace(profile, guided_settle_s=0.0))

    async def body() -> None:
        assert await autopilot._steps(cast(Any, link), profile.autostart_before_climb, 1)
        assert link.calls == before
        assert await autopilot._steps(cast(Any, link), profile.autostart_after_climb, 1)

    asyncio.run(body())
    assert link.calls == before + after
    assert [e for e in host.events if e[0] == "autostart"] == [
        ("autostart", f"{step.value}: accepted")
        for step in (*profile.autostart_before_climb, *profile.autostart_after_climb)
        if step is not AutostartStep.CLIMB
    ]


# ----------------------------------------------------------------------------- messages
def status() -> Status:
    return Status(
        stamp_s=12.5, engaged=True, state="engaged", reason="flying the shot", shot="demo",
        script_time_s=3.0, position_ned_m=[1.0, 2.0, -5.0],
        link=LinkHealth(True, 0.4, "GUIDED", True, True, True, None, None, "earth"),
        inputs=InputsHealth({"man": TargetHealth(0.1, False), "old": TargetHealth(None, True)},
                            lens_lost=False, bus_dropped=2),
        rejects={"lens:stale": 3}, clamps={"geofence": 1},
        solve=SolveHealth(4.0, 9.5, 0), costs=CostTerms(1.0, 2.0, 3.0, 6.0),
        counters={"setpoints_sent": 40},
    )  # fmt: skip


def test_status_round_trips_and_keeps_the_readers_field_names() -> None:
    st = status()
    raw = json.loads(st.encode())
    assert raw["schema"] == STATUS_SCHEMA
    assert list(raw)[1:] == ["stamp_s", "engaged", "state", "reason", "shot", "script_time_s",
                             "position_ned_m", "link", "inputs", "rejects", "clamps", "solve",
                             "costs", "counters"]  # fmt: skip
    assert raw["inputs"]["targets"]["man"] == {"age_s": 0.1, "stale": False}
    assert raw["link"]["waiting_for"] is None and raw["solve"]["p99_ms"] == 9.5
    assert parse_status(st.encode()) == st
    assert parse_status(raw) == st
    no_costs = dict(raw, costs=None)
    assert parse_status(no_costs).costs is None
    with pytest.raises(MessageError):
        parse_status(dict(raw, schema="cinepilot/status/2"))
    with pytest.raises(MessageError):
        parse_status({k: v for k, v in raw.items() if k != "link"})
    with pytest.raises(MessageError):
        parse_status(b"[1, 2]")


def test_plan_round_trips_and_checks_its_rows() -> None:
    rows = [[0.0, 0.0, -5.0], [0.1, 0.0, -5.0]]
    plan = PlanMessage(10.0, 0.1, "mpc", rows, rows, rows, [35.0, 36.0], [5.0, 5.0],
                       [4.0, 4.0], 0.003, 0.002, 0.004, True)  # fmt: skip
    raw = json.loads(plan.encode())
    assert raw["schema"] == PLAN_SCHEMA and plan.steps == 2
    assert parse_plan(raw) == plan and parse_plan(plan.encode()) == plan
    assert parse_plan(dict(raw, solve_time_s=None)).solve_time_s is None
    with pytest.raises(MessageError):
        parse_plan(dict(raw, f_number=[4.0]))
    with pytest.raises(MessageError):
        parse_plan(dict(raw, camera_rpy_rad=[[0.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(MessageError):
        parse_plan({k: v for k, v in raw.items() if k != "kind"})


def test_run_passes_its_flags_as_the_options_of_the_same_names() -> None:
    import argparse
    from dataclasses import fields

    from cinepilot.tools.run import RUN_OPTIONS, add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["-c", "x.toml", "--duration-s", "40", "--autostart"])
    assert set(RUN_OPTIONS) <= {f.name for f in fields(DaemonOptions)}
    assert set(RUN_OPTIONS) | {"config", "log_dir"} == set(vars(args))
    given = DaemonOptions(**{name: getattr(args, name) for name in RUN_OPTIONS})
    assert given.duration_s == 40.0 and given.autostart and not given.land_at_end


def test_a_copy_of_the_last_fused_track_is_refused_before_the_tracker_parses_it() -> None:
    host = FakeHost()
    tracker = TargetTracker(SIM_CONFIG.to_tracker_settings())
    target = TargetInput(cast(Any, host), tracker, Counter(), origin=lambda: None)
    registry = InputRegistry(cast(Any, host))
    registry.register("targets", target.route())
    payload = json.dumps(track_object("man", host.clock_s, "ned", [1.0, 2.0, 0.0])).encode()
    registry.handle("targets", "man", payload, host.clock_s)
    assert target.counters["tracks_accepted"] == 1

    parsed: list[bytes] = []
    update = tracker.update_payload

    def counting(p: bytes, now_s: float, *, expected_id: str | None = None) -> Any:
        parsed.append(p)
        return update(p, now_s, expected_id=expected_id)

    tracker.update_payload = counting  # type: ignore[method-assign]
    for _ in range(100):
        registry.handle("targets", "man", payload, host.clock_s + 0.01)
    assert parsed == []  # the flood of copies never reached the parser
    assert registry.rejects["target:duplicate"] == 100
    # A new track of the same target is parsed and fused as ever.
    later = json.dumps(track_object("man", host.clock_s + 0.02, "ned", [1.0, 2.1, 0.0]))
    registry.handle("targets", "man", later.encode(), host.clock_s + 0.02)
    assert len(parsed) == 1 and target.counters["tracks_accepted"] == 2
