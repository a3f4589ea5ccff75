"""Checks across config tables, and the construction of the program's objects.

Everything a single table cannot know: that shots name defined targets and body points,
that the presets exist and do not clash, that the sequences form one contiguous
timeline from 0 s, that every weight has a value to pull towards, that desired
distances respect the safety distance, and that the MPC's slots fit the script. Each
problem is a :class:`~cinepilot.config.errors.ConfigIssue` with the key path of the file.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from cinepilot.config.errors import ConfigIssue, short_repr
from cinepilot.config.shots_model import (
    DeepFocusConfig,
    ExplicitFocusConfig,
    FocusConfig,
    IsolateFocusConfig,
    RackFocusConfig,
    RelativeFocusConfig,
    SequenceConfig,
    TargetShotConfig,
    WeightsConfig,
)
from cinepilot.config.types import build
from cinepilot.control.settings import MpcSettings, SettingsError
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.shots.errors import PresetError, ShotError
from cinepilot.shots.presets import PresetExpansion, expand_presets, preset
from cinepilot.shots.script import (
    DeepFocus,
    DistanceSweep,
    ExplicitFocus,
    FocusObjective,
    FocusShot,
    ImagePoint,
    RackFocus,
    RelativeFocus,
    ShotScript,
    ShotSequence,
    TargetShot,
    tracked_point_names,
)
from cinepilot.shots.targets import TargetGeometry

if TYPE_CHECKING:
    from cinepilot.config.model import CinepilotConfig

#: Start and end times closer than this are the same instant, seconds.
_TIME_EPS_S = 1e-9
#: The tracker's fixed limits (its defaults), which the config must respect.
_TRACKER_LIMITS = TrackerSettings()


@dataclass(frozen=True)
class CheckedConfig:
    """The result of the cross-section checks: the built objects, or the issues."""

    script: ShotScript | None
    mpc_settings: MpcSettings | None
    issues: tuple[ConfigIssue, ...] = field(default_factory=tuple)


def _suggest(name: str, known: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    return f"did you mean {close[0]!r}? " if close else ""


class _Checker:
    def __init__(self, config: CinepilotConfig) -> None:
        self.config = config
        self.issues: list[ConfigIssue] = []
        self.geometries: dict[str, TargetGeometry] = {}

    def issue(self, path: str, value: object, message: str) -> None:
        text = value if isinstance(value, str) and value.startswith("(") else short_repr(value)
        self.issues.append(ConfigIssue(path, text, message))

    # -- targets -----------------------------------------------------------------------
    def targets(self) -> None:
        first_at: dict[str, int] = {}
        for i, target in enumerate(self.config.targets):
            if target.id in first_at:
                self.issue(
                    f"targets[{i}].id",
                    target.id,
                    f"target ids must be unique; targets[{first_at[target.id]}] already uses it",
                )
                continue
            first_at[target.id] = i
            try:
                self.geometries[target.id] = target.geometry()
            except ShotError as exc:
                self.issue(f"targets[{i}]", target.id, str(exc))

    def known_target(self, path: str, target_id: str) -> bool:
        if target_id in self.geometries:
            return True
        known = list(self.geometries)
        self.issue(
            path,
            target_id,
            f"no target {target_id!r} is defined; {_suggest(target_id, known)}"
            f"defined targets: {', '.join(known) or 'none'} (add a [[targets]] table with "
            f"id = {target_id!r} or fix the name)",
        )
        return False

    # -- timeline ----------------------------------------------------------------------
    def timeline(self, sequences: Sequence[SequenceConfig]) -> list[tuple[float, float] | None]:
        """(start_s, end_s) of every sequence, or None where it cannot be known."""
        starts: list[float | None] = []
        for i, seq in enumerate(sequences):
            p = f"shots.sequences[{i}]"
            if i == 0:
                first = 0.0 if seq.start_s is None else seq.start_s
                if first != 0.0:
                    self.issue(
                        f"{p}.start_s",
                        first,
                        "the first sequence must start at 0 s (script time 0 is when the "
                        "script starts); set start_s = 0 or leave it out",
                    )
                starts.append(0.0)
                continue
            prev = sequences[i - 1]
            prev_start = starts[i - 1]
            if seq.start_s is not None:
                starts.append(seq.start_s)
            elif prev.duration_s is not None and prev_start is not None:
                starts.append(prev_start + prev.duration_s)
            else:
                self.issue(
                    f"{p}.start_s",
                    "(missing)",
                    f"give start_s: shots.sequences[{i - 1}] has no duration_s, so nothing "
                    "says when this sequence starts",
                )
                starts.append(None)
                continue
            this_start = starts[i]
            if prev_start is None or this_start is None:
                continue
            start = this_start
            if start <= prev_start + _TIME_EPS_S:
                self.issue(
                    f"{p}.start_s",
                    start,
                    f"sequences must be in time order: this one must start after "
                    f"shots.sequences[{i - 1}] ({prev.name!r}), which starts at {prev_start:g} s",
                )
            elif prev.duration_s is not None:
                prev_end = prev_start + prev.duration_s
                if start < prev_end - _TIME_EPS_S:
                    self.issue(
                        f"{p}.start_s",
                        start,
                        f"overlaps shots.sequences[{i - 1}] ({prev.name!r}), which runs until "
                        f"{prev_end:g} s: start at {prev_end:g} s or shorten its duration_s",
                    )
                elif start > prev_end + _TIME_EPS_S:
                    self.issue(
                        f"{p}.start_s",
                        start,
                        f"leaves a gap after shots.sequences[{i - 1}] ({prev.name!r}), which "
                        f"ends at {prev_end:g} s: start at {prev_end:g} s, lengthen its "
                        "duration_s, or leave its duration_s out (it then lasts until this one)",
                    )
        spans: list[tuple[float, float] | None] = []
        for i, seq in enumerate(sequences):
            known_start = starts[i]
            if known_start is None:
                spans.append(None)
                continue
            if seq.duration_s is not None:
                end: float | None = known_start + seq.duration_s
            elif i + 1 < len(sequences):
                end = starts[i + 1]
            else:
                end = math.inf
            spans.append(None if end is None or end <= known_start else (known_start, end))
        return spans

    # -- one target in one sequence ----------------------------------------------------
    def expansion(self, path: str, shot: TargetShotConfig) -> PresetExpansion | None:
        ok = True
        for j, name in enumerate(shot.presets):
            try:
                preset(name)
            except PresetError as exc:
                self.issue(f"{path}.presets[{j}]", name, str(exc))
                ok = False
        if not ok:
            return None
        try:
            return expand_presets(shot.presets)
        except PresetError as exc:
            self.issue(f"{path}.presets", list(shot.presets), str(exc))
            return None

    def target_shot(
        self, path: str, target_id: str, shot: TargetShotConfig, weights: WeightsConfig
    ) -> TargetShot | None:
        geometry = self.geometries[target_id]
        expansion = self.expansion(path, shot)
        if expansion is None:
            return None
        n_before = len(self.issues)
        x = 0.5 if expansion.image_x is None else expansion.image_x
        points: dict[str, ImagePoint] = {}
        for name, y in expansion.point_rows:
            if not geometry.has_point(name):
                self.issue(
                    f"{path}.presets",
                    list(shot.presets),
                    f"the presets frame body point {name!r}, which target {target_id!r} "
                    f"({geometry.kind}) does not have; define it in its body_points_frd_m "
                    "or give an explicit composition",
                )
            points[name] = ImagePoint(name, x, y)
        for name, (px, py) in shot.composition.items():
            if not geometry.has_point(name):
                self.issue(
                    f"{path}.composition.{name}",
                    [px, py],
                    f"target {target_id!r} has no body point {name!r}; "
                    f"{_suggest(name, geometry.point_names())}it has: "
                    f"{', '.join(geometry.point_names()) or 'none'}",
                )
            points[name] = ImagePoint(name, px, py)
        distance_m = shot.distance_m if shot.distance_m is not None else expansion.distance_m
        sweep: DistanceSweep | None = expansion.distance_sweep
        if shot.distance_sweep is not None:
            s = shot.distance_sweep
            sweep = DistanceSweep(s.to_m, s.duration_s, s.start_after_s)
        if sweep is not None and distance_m is None:
            self.issue(
                f"{path}.distance_sweep",
                "(a sweep)",
                "a distance sweep needs distance_m to start from; add distance_m",
            )
        min_d = self.config.safety.min_target_distance_m
        checks = (
            (distance_m, "distance_m" if shot.distance_m is not None else "presets"),
            (
                sweep.to_m if sweep is not None else None,
                "distance_sweep.to_m" if shot.distance_sweep is not None else "presets",
            ),
        )
        for value, key in checks:
            if value is not None and value < min_d:
                self.issue(
                    f"{path}.{key}",
                    value,
                    f"desired distance below safety.min_target_distance_m ({min_d:g} m): "
                    "the MPC could never reach it",
                )
        yaw = (
            shot.relative_yaw_rad
            if shot.relative_yaw_rad is not None
            else expansion.relative_yaw_rad
        )
        pitch = (
            shot.relative_pitch_rad
            if shot.relative_pitch_rad is not None
            else expansion.relative_pitch_rad
        )
        roll = shot.relative_roll_rad
        has = {
            "image_weight": bool(points),
            "distance_weight": distance_m is not None,
            "rotation_weight": yaw is not None or pitch is not None or roll is not None,
        }
        what = {
            "image_weight": "no composition points (composition or a size preset)",
            "distance_weight": "no desired distance (distance_m or a size preset)",
            "rotation_weight": "no angle (relative_yaw_rad/pitch/roll or an angle preset)",
        }
        resolved: dict[str, float] = {}
        for name, active in has.items():
            explicit = getattr(shot, name)
            if explicit is not None and explicit > 0.0 and not active:
                self.issue(
                    f"{path}.{name}",
                    explicit,
                    f"a weight with nothing to weigh: this target sets {what[name]}; "
                    "add the desired value or drop the weight",
                )
            default = getattr(weights, name)
            if name == "distance_weight" and expansion.distance_weight is not None:
                default = expansion.distance_weight
            resolved[name] = (explicit if explicit is not None else default) if active else 0.0
        if len(self.issues) > n_before:
            return None
        try:
            return TargetShot(
                target_id=target_id,
                points=tuple(points.values()),
                image_weight=resolved["image_weight"],
                distance_m=distance_m,
                distance_sweep=sweep,
                distance_weight=resolved["distance_weight"],
                relative_yaw_rad=yaw,
                relative_pitch_rad=pitch,
                relative_roll_rad=roll,
                rotation_weight=resolved["rotation_weight"],
                presets=tuple(shot.presets),
            )
        except ShotError as exc:
            self.issue(path, "(this table)", str(exc))
            return None

    # -- focus -------------------------------------------------------------------------
    def focus(self, path: str, focus: FocusConfig, weights: WeightsConfig) -> FocusShot | None:
        objective: FocusObjective
        if isinstance(focus, RelativeFocusConfig | IsolateFocusConfig):
            if not self.known_target(f"{path}.target", focus.target):
                return None
            objective = RelativeFocus(
                focus.target,
                focus.near_offset_m,
                focus.far_offset_m,
                style="relative" if isinstance(focus, RelativeFocusConfig) else "isolate",
            )
        elif isinstance(focus, DeepFocusConfig):
            ok = all(
                self.known_target(f"{path}.targets[{j}]", t) for j, t in enumerate(focus.targets)
            )
            if not ok:
                return None
            ids = focus.targets or tuple(self.geometries)
            objective = DeepFocus(tuple(ids), focus.near_margin_m)
        elif isinstance(focus, RackFocusConfig):
            a = self.known_target(f"{path}.from_target", focus.from_target)
            b = self.known_target(f"{path}.to_target", focus.to_target)
            if not (a and b):
                return None
            objective = RackFocus(
                focus.from_target,
                focus.to_target,
                focus.start_after_s,
                focus.rack_duration_s,
                focus.near_offset_m,
                focus.far_offset_m,
            )
        elif isinstance(focus, ExplicitFocusConfig):
            objective = ExplicitFocus(focus.near_m, focus.far_m)
        else:  # pragma: no cover - the discriminated union admits nothing else
            self.issue(path, "(this table)", "unknown focus mode")
            return None
        near_w = focus.near_weight if focus.near_weight is not None else weights.near_weight
        far_w = focus.far_weight if focus.far_weight is not None else weights.far_weight
        return FocusShot(objective, near_w, far_w)

    # -- the whole script --------------------------------------------------------------
    def script(self) -> ShotScript | None:
        shots = self.config.shots
        n_before = len(self.issues)
        spans = self.timeline(shots.sequences)
        names: dict[str, int] = {}
        sequences: list[ShotSequence] = []
        too_long_by_default: list[str] = []
        for i, seq in enumerate(shots.sequences):
            p = f"shots.sequences[{i}]"
            if seq.name in names:
                self.issue(
                    f"{p}.name",
                    seq.name,
                    f"sequence names must be unique; shots.sequences[{names[seq.name]}] has it",
                )
            names.setdefault(seq.name, i)
            span = spans[i]
            blend = seq.blend_s if seq.blend_s is not None else shots.blend_s
            if i == 0:
                blend = 0.0  # nothing to blend from
            if span is not None and blend > span[1] - span[0] + _TIME_EPS_S:
                if seq.blend_s is not None:
                    self.issue(
                        f"{p}.blend_s",
                        blend,
                        f"blend longer than the sequence ({span[1] - span[0]:g} s): the next "
                        "sequence would start mid-blend; make it at most the duration",
                    )
                else:
                    too_long_by_default.append(f"{i} ({span[1] - span[0]:g} s)")
            focus = None
            if seq.focus is not None:
                focus = self.focus(f"{p}.focus", seq.focus, shots.default_weights)
            targets: list[TargetShot] = []
            for target_id, shot in seq.targets.items():
                tp = f"{p}.targets.{target_id}"
                if not self.known_target(tp, target_id):
                    continue
                built = self.target_shot(tp, target_id, shot, shots.default_weights)
                if built is not None:
                    targets.append(built)
            if span is None and len(self.issues) == n_before:
                # Never drop a sequence silently: say why it has no time span.
                self.issue(
                    f"{p}.start_s",
                    seq.start_s if seq.start_s is not None else "(missing)",
                    "this sequence has no time span (its start or end cannot be computed); "
                    "give start_s and duration_s explicitly",
                )
            if span is None or len(self.issues) > n_before:
                continue
            try:
                sequences.append(
                    ShotSequence(seq.name, span[0], span[1], blend, focus, tuple(targets))
                )
            except ShotError as exc:
                self.issue(p, "(this table)", str(exc))
        if too_long_by_default:
            self.issue(
                "shots.blend_s",
                shots.blend_s,
                "blend longer than sequences "
                f"{', '.join(too_long_by_default)}: the next sequence would start mid-blend; "
                "lower it, or give those sequences their own blend_s",
            )
        if len(self.issues) > n_before:
            return None
        try:
            return ShotScript(tuple(sequences), tuple(self.geometries.values()), shots.name)
        except ShotError as exc:
            self.issue("shots", "(the script)", str(exc))
            return None

    # -- settings ----------------------------------------------------------------------
    def tracked_points(self, script: ShotScript) -> None:
        limit = _TRACKER_LIMITS.max_body_points
        for i, target in enumerate(self.config.targets):
            names = tracked_point_names(script, target.id)
            if len(names) > limit:
                self.issue(
                    f"targets[{i}].body_points_frd_m",
                    list(names),
                    f"the tracker predicts at most {limit} body points per target, and "
                    f"{target.id!r} has {len(names)} configured or framed: drop some",
                )

    def mpc_settings(self, script: ShotScript) -> MpcSettings | None:
        config = self.config
        needed = script.max_points_per_target()
        slots = config.mpc.max_points_per_target
        if slots is not None and slots < needed:
            self.issue(
                "mpc.max_points_per_target",
                slots,
                f"the shot script frames up to {needed} points of one target: "
                f"set at least {needed} or leave it out",
            )
            return None
        takeoff = config.vehicle.takeoff_altitude_m
        floor, ceiling = config.safety.altitude_floor_m, config.safety.altitude_ceiling_m
        if not floor <= takeoff <= ceiling:
            self.issue(
                "vehicle.takeoff_altitude_m",
                takeoff,
                f"must lie between safety.altitude_floor_m ({floor:g}) and "
                f"safety.altitude_ceiling_m ({ceiling:g})",
            )
        m = config.mpc
        try:
            return build(
                MpcSettings,
                m,
                horizon=m.horizon_steps,
                max_targets=len(config.targets),
                max_points_per_target=slots if slots is not None else needed,
                image_huber_px=m.image_huber_px or None,
                regularisation=config.regularisation_weights(),
                lens=config.lens_limits(),
                safety=config.safety_limits(),
            )
        except SettingsError as exc:
            self.issue("mpc", "(this table)", str(exc))
            return None


def check_config(config: CinepilotConfig) -> CheckedConfig:
    """Run the cross-section checks; build the shot script and MPC settings if they pass."""
    checker = _Checker(config)
    checker.targets()
    script = checker.script()
    settings = None
    if script is not None:
        checker.tracked_points(script)
        settings = checker.mpc_settings(script)
    if checker.issues:
        return CheckedConfig(None, None, tuple(checker.issues))
    return CheckedConfig(script, settings, ())
