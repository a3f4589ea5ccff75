"""The keep-out kinds: every module here that subclasses :class:`KeepOut` is one."""

from __future__ import annotations

import importlib
import pkgutil

from cinepilot.control.problem.keepouts.base import KeepOut, Sphere
from cinepilot.control.problem.keepouts.people import People

__all__ = ["KeepOut", "People", "Sphere", "kinds"]


def kinds() -> list[type[KeepOut]]:
    """Every keep-out kind, by name: each module of this package is imported once."""
    for info in pkgutil.iter_modules(__path__):
        importlib.import_module(f"{__name__}.{info.name}")
    return [KeepOut._kinds[name] for name in sorted(KeepOut._kinds)]
