"""MPC problems as data: recorded from a running daemon, replayed by the bench.

A problem is everything one solve depends on: the state snapshot and its time, the
horizon reference, and the previous plan the solve starts from. The solver process
records the hard ones (failed, slow, or with no previous plan: an engagement) when
``CINEPILOT_RECORD_PROBLEMS`` names a file (JSON lines, appended), e.g.

    CINEPILOT_RECORD_PROBLEMS=/tmp/hard.jsonl cinepilot sim

and ``cinepilot/control/data/hard_problems.json.gz`` ships a selection of them (made by
``python -m cinepilot.control.problems OUT RECORDING...``), which ``cinepilot bench``
adds to its seeded closed loop so that its tail is the daemon's.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import sys
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cinepilot.control.plan import Plan, SolveFailure
from cinepilot.control.references import (
    FocusReference,
    HorizonReference,
    PointReference,
    StepReference,
    TargetReference,
)
from cinepilot.control.settings import Bounds, LensLimits, MpcSettings, SafetyLimits
from cinepilot.core.geometry import FloatArray

#: Environment variable naming the file the solver process appends hard problems to.
RECORD_ENV = "CINEPILOT_RECORD_PROBLEMS"
#: A solve slower than this (ms) is recorded (override: CINEPILOT_RECORD_SLOW_MS).
DEFAULT_SLOW_MS = 15.0
HARD_PROBLEMS_FILE = "hard_problems.json.gz"


@dataclass(frozen=True)
class RecordedProblem:
    #: Why it was recorded: "cold", "slow 41.3 ms", "failed not_converged".
    label: str
    now_s: float
    state: FloatArray
    reference: HorizonReference
    warm_start: Plan | None
    #: The limits the daemon solved it under (its plan margins included), None: defaults.
    safety: SafetyLimits | None = None
    lens: LensLimits | None = None

    @property
    def horizon(self) -> int:
        return len(self.reference.steps)


def _num(v: float) -> float | str:
    return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")


def _unnum(v: float | str) -> float:
    return float(v)


def _reference_to_json(ref: HorizonReference) -> dict[str, Any]:
    steps = []
    for st in ref.steps:
        steps.append(
            {
                "targets": [
                    {
                        "id": t.target_id,
                        "position_ned_m": [float(c) for c in t.position_ned_m],
                        "desired_distance_m": t.desired_distance_m,
                        "distance_weight": t.distance_weight,
                        "desired_camera_rotation": np.asarray(t.desired_camera_rotation)
                        .reshape(9)
                        .tolist(),
                        "rotation_weight": t.rotation_weight,
                    }
                    for t in st.targets
                ],
                "points": [
                    {
                        "id": pt.target_id,
                        "point": pt.point_name,
                        "position_ned_m": [float(c) for c in pt.position_ned_m],
                        "desired_px": list(pt.desired_px),
                        "weight": pt.weight,
                    }
                    for pt in st.points
                ],
                "focus": {
                    "near_m": _num(st.focus.near_m),
                    "far_m": _num(st.focus.far_m),
                    "near_weight": st.focus.near_weight,
                    "far_weight": st.focus.far_weight,
                },
            }
        )
    return {"shot_name": ref.shot_name, "steps": steps}


def _reference_from_json(d: dict[str, Any]) -> HorizonReference:
    steps = []
    for st in d["steps"]:
        targets = tuple(
            TargetReference(
                t["id"],
                np.array(t["position_ned_m"], dtype=float),
                float(t["desired_distance_m"]),
                float(t["distance_weight"]),
                np.array(t["desired_camera_rotation"], dtype=float).reshape(3, 3),
                float(t["rotation_weight"]),
            )
            for t in st["targets"]
        )
        points = tuple(
            PointReference(
                p["id"],
                p["point"],
                np.array(p["position_ned_m"], dtype=float),
                (float(p["desired_px"][0]), float(p["desired_px"][1])),
                float(p["weight"]),
            )
            for p in st["points"]
        )
        f = st["focus"]
        focus = FocusReference(
            _unnum(f["near_m"]), _unnum(f["far_m"]), float(f["near_weight"]), float(f["far_weight"])
        )
        steps.append(StepReference(targets, points, focus))
    return HorizonReference(tuple(steps), shot_name=str(d.get("shot_name", "")))


def _plan_to_json(plan: Plan | None) -> dict[str, Any] | None:
    if plan is None:
        return None
    return {
        "stamp_s": plan.stamp_s,
        "dt_s": plan.dt_s,
        "states": plan.states.tolist(),
        "inputs": plan.inputs.tolist(),
        "kind": plan.kind,
        "source_end_s": plan.source_end_s,
    }


def _plan_from_json(d: dict[str, Any] | None) -> Plan | None:
    if d is None:
        return None
    return Plan(
        stamp_s=float(d["stamp_s"]),
        dt_s=float(d["dt_s"]),
        states=np.array(d["states"], dtype=float),
        inputs=np.array(d["inputs"], dtype=float),
        kind=str(d["kind"]),
        source_end_s=None if d["source_end_s"] is None else float(d["source_end_s"]),
    )


def _limit_value(v: Any) -> Any:
    if isinstance(v, dict):
        return Bounds(float(v["low"]), float(v["high"]))
    return None if v is None else float(v)


def _limits_from_json(cls: type[Any], d: dict[str, Any] | None) -> Any:
    if d is None:
        return None
    fields = {k: _limit_value(v) for k, v in d.items()}
    return cls(**fields)


def problem_to_json(p: RecordedProblem) -> dict[str, Any]:
    return {
        "label": p.label,
        "now_s": p.now_s,
        "state": [float(v) for v in p.state],
        "reference": _reference_to_json(p.reference),
        "warm_start": _plan_to_json(p.warm_start),
        "safety": None if p.safety is None else asdict(p.safety),
        "lens": None if p.lens is None else asdict(p.lens),
    }


def problem_from_json(d: dict[str, Any]) -> RecordedProblem:
    return RecordedProblem(
        label=str(d["label"]),
        now_s=float(d["now_s"]),
        state=np.array(d["state"], dtype=float),
        reference=_reference_from_json(d["reference"]),
        warm_start=_plan_from_json(d["warm_start"]),
        safety=_limits_from_json(SafetyLimits, d.get("safety")),
        lens=_limits_from_json(LensLimits, d.get("lens")),
    )


def read_problems(path: Path) -> list[RecordedProblem]:
    """Problems from a JSON-lines recording or a JSON list (the shipped file, gzipped)."""
    text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    if text.lstrip().startswith("["):
        return [problem_from_json(d) for d in json.loads(text)]
    return [problem_from_json(json.loads(line)) for line in text.splitlines() if line.strip()]


def shipped_hard_problems(horizon: int) -> list[RecordedProblem]:
    """The shipped hard problems recorded at ``horizon`` (none at other horizons)."""
    data = resources.files("cinepilot.control").joinpath("data").joinpath(HARD_PROBLEMS_FILE)
    if not data.is_file():
        return []
    return [
        problem_from_json(d)
        for d in json.loads(gzip.decompress(data.read_bytes()).decode())
        if len(d["reference"]["steps"]) == horizon
    ]


class ProblemRecorder:
    """Appends the hard problems a solver process meets to a JSON-lines file."""

    def __init__(
        self, path: Path, slow_ms: float = DEFAULT_SLOW_MS, settings: MpcSettings | None = None
    ) -> None:
        self.path = path
        self.slow_ms = slow_ms
        self.settings = settings

    @classmethod
    def from_environment(cls, settings: MpcSettings | None = None) -> ProblemRecorder | None:
        path = os.environ.get(RECORD_ENV)
        if not path:
            return None
        slow = float(os.environ.get("CINEPILOT_RECORD_SLOW_MS", DEFAULT_SLOW_MS))
        return cls(Path(path), slow, settings)

    def observe(
        self,
        state: FloatArray,
        reference: HorizonReference,
        now_s: float,
        warm_start: Plan | None,
        result: Plan | SolveFailure,
    ) -> None:
        st = result.stats
        ms = st.solve_time_s * 1e3 if st is not None else 0.0
        how = f"{st.solver} {st.iterations} it {st.status}" if st is not None else "no stats"
        if isinstance(result, SolveFailure):
            label = f"failed {result.reason.value} ({ms:.1f} ms, {how})"
        elif warm_start is None:
            label = f"cold ({ms:.1f} ms, {how})"
        elif ms > self.slow_ms:
            label = f"slow {ms:.1f} ms ({how})"
        else:
            return
        if not np.all(np.isfinite(state)):
            return
        x = np.asarray(state, dtype=float)
        s = self.settings
        problem = RecordedProblem(
            label,
            now_s,
            x,
            reference,
            warm_start,
            None if s is None else s.safety,
            None if s is None else s.lens,
        )
        with open(self.path, "a") as f:
            f.write(json.dumps(problem_to_json(problem)) + "\n")


def _rounded(value: Any) -> Any:
    # Seven significant digits: the problems stay the same to well within the solver's
    # tolerance, and the file a tenth of the size.
    if isinstance(value, float):
        return float(f"{value:.7g}")
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def write_shipped(out: Path, recordings: list[Path]) -> int:
    """Write the problems of ``recordings`` (JSON lines) as one gzipped JSON list."""
    items: list[dict[str, Any]] = []
    for path in recordings:
        items += [_rounded(problem_to_json(p)) for p in read_problems(path)]
    out.write_bytes(gzip.compress(json.dumps(items, separators=(",", ":")).encode(), 9))
    return len(items)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        print("usage: python -m cinepilot.control.problems OUT.json.gz RECORDING.jsonl...")
        sys.exit(2)
    n = write_shipped(Path(sys.argv[1]), [Path(a) for a in sys.argv[2:]])
    print(f"{n} problems in {sys.argv[1]}")
