"""The keep-out kinds: every module here that subclasses :class:`KeepOut` is one."""

from __future__ import annotations

import functools
import importlib
import pkgutil
from collections.abc import Iterable, Mapping

from cinepilot.control.problem.keepouts.base import KeepOut, Sphere
from cinepilot.control.problem.keepouts.people import People
from cinepilot.control.settings import SafetyLimits
from cinepilot.core.geometry import FloatArray

__all__ = ["KeepOut", "People", "Sphere", "kinds", "spheres_now"]


@functools.cache
def _import_all() -> None:
    for info in pkgutil.iter_modules(__path__):
        importlib.import_module(f"{__name__}.{info.name}")


def kinds() -> list[type[KeepOut]]:
    """Every keep-out kind, by name (each module of this package imported once)."""
    _import_all()
    return [KeepOut._kinds[name] for name in sorted(KeepOut._kinds)]


def spheres_now(limits: SafetyLimits, now: Mapping[str, Iterable[FloatArray]]) -> list[Sphere]:
    """Every kind's spheres at what is known now (``now``: centres by kind name; a kind
    not in it gets none), for the clamp."""
    return [s for kind in kinds() for s in kind.spheres(limits, now.get(kind.name, ()))]
