"""The cinepilot config file (TOML), as validated, immutable pydantic models.

One file describes one vehicle: the MAVLink link, Zenoh, the camera and lens, the MPC,
the safety limits, the targets, the tracker and the shot script. Every key carries its
unit in its name or in its doc comment; unknown keys are errors. Load files with
:func:`cinepilot.config.loader.load_config`; the models' methods build the program's own
frozen dataclasses (:class:`~cinepilot.control.settings.MpcSettings`,
:class:`~cinepilot.core.camera.CameraModel`, :class:`~cinepilot.shots.script.ShotScript`),
so no raw dict travels past the loader.

Each table's model lives with its kin: :mod:`~cinepilot.config.links` (vehicle, Zenoh),
:mod:`~cinepilot.config.optics` (camera, lens), :mod:`~cinepilot.config.control` (MPC,
safety), :mod:`~cinepilot.config.targets` (targets, tracker),
:mod:`~cinepilot.config.shots_model` and :mod:`~cinepilot.config.ground` (console,
Foxglove); this module composes them. Checks that involve one table live on its model;
checks across tables (shots against targets, the timeline, MPC slots against the script)
in :mod:`cinepilot.config.semantic`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from cinepilot.config.control import MpcConfig, SafetyConfig
from cinepilot.config.errors import SEMANTIC_ERROR_TYPE, ConfigError
from cinepilot.config.ground import ConsoleConfig, FoxgloveConfig
from cinepilot.config.links import VehicleConfig, ZenohConfig
from cinepilot.config.optics import CameraConfig, LensConfig
from cinepilot.config.shots_model import ShotsConfig
from cinepilot.config.targets import TargetConfig, TrackerConfig
from cinepilot.config.types import Section, build
from cinepilot.control.settings import LensLimits, MpcSettings, RegularisationWeights, SafetyLimits
from cinepilot.core.camera import CameraModel
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.shots.script import ShotScript, tracked_point_names
from cinepilot.shots.targets import TargetGeometry


class CinepilotConfig(Section):
    """A whole cinepilot config file."""

    schema_version: Literal[1] = 1
    """Version of this file format."""
    vehicle: VehicleConfig
    """The vehicle and its MAVLink link."""
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)
    """The Zenoh session."""
    camera: CameraConfig = Field(default_factory=CameraConfig)
    """The image sensor."""
    lens: LensConfig = Field(default_factory=LensConfig)
    """The lens."""
    mpc: MpcConfig = Field(default_factory=MpcConfig)
    """The MPC."""
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    """Safety limits."""
    targets: tuple[TargetConfig, ...] = Field(min_length=1)
    """The targets, as [[targets]] tables."""
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)
    """Target tracking."""
    shots: ShotsConfig
    """The shot script."""
    console: ConsoleConfig = Field(default_factory=ConsoleConfig)
    """The ground console (``cinepilot console``): where it serves, TLS and credentials."""
    foxglove: FoxgloveConfig = Field(default_factory=FoxgloveConfig)
    """The daemon's live Foxglove WebSocket server and Foxglove channels in the log."""

    @model_validator(mode="after")
    def _across_sections(self) -> CinepilotConfig:
        from cinepilot.config.semantic import check_config

        issues = check_config(self).issues
        if issues:
            raise PydanticCustomError(
                SEMANTIC_ERROR_TYPE,
                "{count} cross-section issue(s)",
                {"count": len(issues), "issues": issues},
            )
        return self

    def key_prefix(self) -> str:
        """Prefix of every Zenoh key: the configured one or ``cinepilot/<vehicle name>``."""
        return self.zenoh.key_prefix or f"cinepilot/{self.vehicle.name}"

    def camera_model(self) -> CameraModel:
        return self.camera.camera_model()

    def lens_limits(self) -> LensLimits:
        return self.lens.lens_limits()

    def safety_limits(self) -> SafetyLimits:
        return self.safety.safety_limits()

    def regularisation_weights(self) -> RegularisationWeights:
        return build(RegularisationWeights, self.mpc.regularisation)

    def to_tracker_settings(self) -> TrackerSettings:
        """The tracker's settings: this file's noise and timing, and per target the body
        points the tracker predicts (those configured and those the script frames, at the
        same offsets the shot references use)."""
        script = self.shot_script()
        per_target: dict[str, dict[str, tuple[float, float, float]]] = {}
        for geometry in script.targets:
            points: dict[str, tuple[float, float, float]] = {}
            for name in tracked_point_names(script, geometry.target_id):
                x, y, z = (float(c) for c in geometry.offset_frd_m(name))
                points[name] = (x, y, z)
            per_target[geometry.target_id] = points
        return build(
            TrackerSettings,
            self.tracker,
            # Targets this file does not know get no body points.
            body_points_frd_m={},
            target_body_points_frd_m=per_target,
        )

    def target_geometries(self) -> tuple[TargetGeometry, ...]:
        return tuple(t.geometry() for t in self.targets)

    def shot_script(self) -> ShotScript:
        """The shot script with presets expanded, as the reference function takes it."""
        from cinepilot.config.semantic import check_config

        checked = check_config(self)
        if checked.script is None:
            raise ConfigError(checked.issues)
        return checked.script

    def mpc_settings(self) -> MpcSettings:
        """The controller's settings; the MPC's slots fit the targets and the shot script."""
        from cinepilot.config.semantic import check_config

        checked = check_config(self)
        if checked.mpc_settings is None:
            raise ConfigError(checked.issues)
        return checked.mpc_settings

    def replace_shots(self, shots: Mapping[str, Any]) -> CinepilotConfig:
        """This config with another shot script (a run-time ``shot`` message's body).

        Raises :class:`ConfigError` with paths under ``shots``; the MPC slots stay those
        of this config, so the new script must fit ``mpc_settings()``.
        """
        from cinepilot.config.loader import config_from_mapping

        data = self.model_dump()
        data["shots"] = dict(shots)
        # The running MPC was built with these slots; the new script must fit them.
        data["mpc"]["max_points_per_target"] = self.mpc_settings().max_points_per_target
        return config_from_mapping(data, source="shots replacement")
