"""The configs that ship with cinepilot, found in a checkout or in the installed package.

The canonical files are ``configs/*.toml`` at the top of the repository (where SPEC
says they ship and where people edit them). The package carries a byte-identical copy
in ``cinepilot/configs/`` (package data, so an installed ``cinepilot`` finds them);
:func:`sync_package_configs` (``python -m cinepilot.config.shipped``) writes the copy,
and a test fails when the two differ. A copy rather than a symlink because symlinks do
not survive every checkout, sdist and wheel.
"""

from __future__ import annotations

import filecmp
import shutil
import sys
from importlib import resources
from pathlib import Path

#: The configs every build ships, by name (the file is ``<name>.toml``).
SHIPPED_CONFIG_NAMES: tuple[str, ...] = ("sim", "paper", "ardupilot", "px4")


class ShippedConfigNotFoundError(FileNotFoundError):
    """No shipped config of that name."""


def repo_configs_dir() -> Path | None:
    """``configs/`` of the source checkout this package runs from, if it runs from one."""
    root = Path(__file__).resolve().parents[2]
    folder = root / "configs"
    if (root / "pyproject.toml").is_file() and folder.is_dir():
        return folder
    return None


def package_configs_dir() -> Path:
    """The package-data copy, ``cinepilot/configs/``."""
    return Path(str(resources.files("cinepilot").joinpath("configs")))


def shipped_config_path(name: str) -> Path:
    """Path of ``configs/<name>.toml``: the checkout's if present, else the package's."""
    stem = name.removesuffix(".toml")
    folders = [d for d in (repo_configs_dir(), package_configs_dir()) if d is not None]
    for folder in folders:
        candidate = folder / f"{stem}.toml"
        if candidate.is_file():
            return candidate
    raise ShippedConfigNotFoundError(
        f"no shipped config {stem!r}; shipped configs: {', '.join(shipped_config_names())}"
    )


def shipped_config_names() -> tuple[str, ...]:
    """Names of every shipped config found (checkout and package)."""
    folders = [d for d in (repo_configs_dir(), package_configs_dir()) if d is not None]
    names = {p.stem for d in folders if d.is_dir() for p in d.glob("*.toml")}
    return tuple(sorted(names))


def package_copy_differences() -> list[str]:
    """Names whose package copy is missing, stale or extra (empty: in sync)."""
    repo = repo_configs_dir()
    if repo is None:
        return []
    package = package_configs_dir()
    canonical = {p.name for p in repo.glob("*.toml")}
    copied = {p.name for p in package.glob("*.toml")} if package.is_dir() else set()
    differ = [
        n
        for n in sorted(canonical)
        if n not in copied or not filecmp.cmp(repo / n, package / n, shallow=False)
    ]
    return differ + sorted(copied - canonical)


def sync_package_configs() -> list[Path]:
    """Make ``cinepilot/configs/`` a copy of the checkout's ``configs/``; returns what changed."""
    repo = repo_configs_dir()
    if repo is None:
        raise ShippedConfigNotFoundError("not running from a source checkout: nothing to sync")
    package = package_configs_dir()
    package.mkdir(exist_ok=True)
    changed: list[Path] = []
    canonical = {p.name for p in repo.glob("*.toml")}
    for name in sorted(canonical):
        target = package / name
        if not target.is_file() or not filecmp.cmp(repo / name, target, shallow=False):
            shutil.copyfile(repo / name, target)
            changed.append(target)
    for stale in sorted(package.glob("*.toml")):
        if stale.name not in canonical:
            stale.unlink()
            changed.append(stale)
    return changed


if __name__ == "__main__":
    for path in sync_package_configs():
        print(f"synced {path}")
    sys.exit(0)
