"""The config file: TOML, validated once at load, turned into the program's typed objects.

- :func:`load_config` (``loader``): a file to a :class:`CinepilotConfig` or a
  :class:`ConfigError` listing every issue with its key path;
- :class:`CinepilotConfig` (``model``): the validated file, with ``mpc_settings()``,
  ``camera_model()``, ``shot_script()``, ``key_prefix()`` and friends;
- ``shipped``: the configs that ship with cinepilot (``shipped_config_path(name)``);
  ``check``: ``cinepilot check``.

The names below are imported on first use, so that importing a submodule (the console
script imports ``check`` just to build its parser) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cinepilot.config.errors import ConfigError, ConfigIssue
    from cinepilot.config.loader import config_from_mapping, load_config, parse_config
    from cinepilot.config.model import CinepilotConfig

_EXPORTS = {
    "CinepilotConfig": "cinepilot.config.model",
    "ConfigError": "cinepilot.config.errors",
    "ConfigIssue": "cinepilot.config.errors",
    "config_from_mapping": "cinepilot.config.loader",
    "load_config": "cinepilot.config.loader",
    "parse_config": "cinepilot.config.loader",
}

__all__ = [
    "CinepilotConfig",
    "ConfigError",
    "ConfigIssue",
    "config_from_mapping",
    "load_config",
    "parse_config",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cinepilot.config' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
