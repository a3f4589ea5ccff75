"""Load and validate a config: TOML text or a mapping in, a :class:`CinepilotConfig` out.

Every failure (a missing file, a TOML syntax error, a schema or cross-section problem)
raises :class:`~cinepilot.config.errors.ConfigError` listing all issues found.
Relative paths in the file (signing key, Zenoh config) are resolved against the
folder of the config file, and must exist when a file is loaded.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from cinepilot.config.errors import ConfigError, ConfigIssue, issues_from_validation_error
from cinepilot.config.model import CinepilotConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib


def config_from_mapping(
    data: Mapping[str, Any],
    *,
    source: str | None = None,
    base_dir: Path | None = None,
    check_files: bool = False,
) -> CinepilotConfig:
    """Validate parsed TOML (or an equivalent mapping) into a config."""
    context = {"base_dir": base_dir, "check_files": check_files}
    try:
        return CinepilotConfig.model_validate(dict(data), context=context)
    except ValidationError as exc:
        raise ConfigError(issues_from_validation_error(exc, CinepilotConfig), source) from None


def parse_config(
    text: str,
    *,
    source: str | None = None,
    base_dir: Path | None = None,
    check_files: bool = False,
) -> CinepilotConfig:
    """Parse and validate TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        issue = ConfigIssue("(syntax)", "(the file)", f"not valid TOML: {exc}")
        raise ConfigError([issue], source) from None
    return config_from_mapping(data, source=source, base_dir=base_dir, check_files=check_files)


def load_config(path: str | os.PathLike[str]) -> CinepilotConfig:
    """Read, parse and validate a config file; files it names must exist."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError([ConfigIssue("(file)", str(p), "no such file")], str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError([ConfigIssue("(file)", str(p), f"cannot read: {exc}")], str(p)) from None
    return parse_config(text, source=str(p), base_dir=p.resolve().parent, check_files=True)
