"""Session-wide test setup.

The MPC runs on compiled solver code by default; compiling a problem shape takes seconds
(longer horizons longer), so the whole session, and every daemon subprocess it starts,
shares one solver cache: each shape is compiled once per run, not once per test. A fresh
directory per run keeps CI honest (a fresh machine has an empty cache); set
CINEPILOT_SOLVER_CACHE to reuse one across runs.
"""

from __future__ import annotations

import os
import tempfile

import pytest

_SESSION_CACHE: tempfile.TemporaryDirectory[str] | None = None


def pytest_configure(config: pytest.Config) -> None:
    global _SESSION_CACHE
    if not os.environ.get("CINEPILOT_SOLVER_CACHE"):
        _SESSION_CACHE = tempfile.TemporaryDirectory(prefix="cinepilot-solver-cache-")
        # Before any test imports the MPC; subprocesses inherit it.
        os.environ["CINEPILOT_SOLVER_CACHE"] = _SESSION_CACHE.name


def pytest_unconfigure(config: pytest.Config) -> None:
    global _SESSION_CACHE
    if _SESSION_CACHE is not None:
        os.environ.pop("CINEPILOT_SOLVER_CACHE", None)
        _SESSION_CACHE.cleanup()
        _SESSION_CACHE = None


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """How much of the run went into compiling solver code (it counts against CI)."""
    import json
    from pathlib import Path

    if _SESSION_CACHE is None:
        return
    infos = [json.loads(p.read_text()) for p in Path(_SESSION_CACHE.name).glob("*.json")]
    if infos:
        total = sum(float(i["build_time_s"]) for i in infos)
        names = ", ".join(sorted(f"{i['name']} {i['build_time_s']:.0f} s" for i in infos))
        terminalreporter.write_line(
            f"solver code compiled {len(infos)}x, {total:.0f} s in all: {names}"
        )
