"""Session-wide test setup.

The MPC runs on compiled solver code by default; compiling a problem shape takes seconds
(longer horizons longer), so the whole session, and every daemon subprocess it starts,
shares one solver cache: each shape is compiled once per run, not once per test. A fresh
directory per run keeps CI honest (a fresh machine has an empty cache); set
CINEPILOT_SOLVER_CACHE to reuse one across runs.

Most tests keep one core busy; the problems of the two shipped configs that the flights
and the evaluation fly (``sim`` and ``paper``, each its fatrop, real-time-iteration and
Ipopt code) are compiled meanwhile by ``cinepilot build-solver`` in a background process
on the other core. A test that needs one of them before it is done waits for it on the
cache's lock (codegen.ensure_library), as it would for its own build.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

_SESSION_CACHE: tempfile.TemporaryDirectory[str] | None = None
_PREFETCH: subprocess.Popen[bytes] | None = None

#: Build the shipped configs' solver code, one after the other (one core).
_PREFETCH_CODE = """
from cinepilot.cli import main
from cinepilot.config.shipped import shipped_config_path
for name in ("sim", "paper"):
    main(["build-solver", "-c", str(shipped_config_path(name))])
"""


def pytest_configure(config: pytest.Config) -> None:
    global _SESSION_CACHE, _PREFETCH
    if not os.environ.get("CINEPILOT_SOLVER_CACHE"):
        _SESSION_CACHE = tempfile.TemporaryDirectory(prefix="cinepilot-solver-cache-")
        # Before any test imports the MPC; subprocesses inherit it.
        os.environ["CINEPILOT_SOLVER_CACHE"] = _SESSION_CACHE.name
        _PREFETCH = subprocess.Popen(
            [sys.executable, "-c", _PREFETCH_CODE],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # its own group: the compiler it runs goes with it
        )


#: The test layers (``pytest -m unit`` runs the fast one; ``make test`` runs them all).
#: unit: pure functions, models and parsers in one process, no sockets, no compiled solver.
#: integration: real sockets, subprocesses, Zenoh sessions, compiled solver code.
#: system: whole flights (the mock or the firmware), the browser, the offline evaluation.
#: Every test module is named here once: a new module must choose its layer.
_LAYER_MODULES = {
    "unit": """
    test_autopilot_profile test_commands_safety test_config test_console_view test_costs
    test_daemon_history test_daemon_parts test_estimation test_fuzz_config test_fuzz_inputs
    test_geodesy test_geometry test_gimbal_frames test_lens_sim test_mavlink_records
    test_messages test_motion test_optics test_presets test_renderer test_scene test_shots
    test_sitl_pacing test_sitl_profiles test_tracks
    """,
    "integration": """
    test_closed_loop test_console_api test_console_listen test_console_secure
    test_daemon_bus test_daemon_faults test_daemon_targets test_foxglove test_link_backend
    test_mpc test_offline_loop test_problem test_readiness test_recorder test_sdnotify
    test_signing_e2e test_sitl_firmware_ports test_sitl_mavsdk test_sitl_vehicle
    test_solver_code test_solver_process test_systemd_unit test_terminal test_vehicle_link
    test_vehicle_link_mavsdk test_zenoh_nodes test_zenoh_security
    """,
    "system": """
    test_bench_daemon test_chaos test_console_browser test_console_sim test_crash_restart
    test_evaluate test_firmware test_report test_sim_e2e test_sitl_run
    """,
}
LAYERS: dict[str, str] = {
    module: layer for layer, modules in _LAYER_MODULES.items() for module in modules.split()
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test with its module's layer; a module with no layer is an error."""
    unlayered: set[str] = set()
    for item in items:
        module = item.path.stem
        layer = LAYERS.get(module)
        if layer is None:
            unlayered.add(module)
            continue
        item.add_marker(getattr(pytest.mark, layer))
    if unlayered:
        raise pytest.UsageError(
            "tests/conftest.py LAYERS names no layer (unit, integration or system) for: "
            + ", ".join(sorted(unlayered))
        )


def pytest_unconfigure(config: pytest.Config) -> None:
    global _SESSION_CACHE, _PREFETCH
    if _PREFETCH is not None:
        # Done long before the last test on a full run; a short selection stops it.
        if _PREFETCH.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(_PREFETCH.pid, signal.SIGKILL)
        _PREFETCH.wait()
        _PREFETCH = None
    if _SESSION_CACHE is not None:
        os.environ.pop("CINEPILOT_SOLVER_CACHE", None)
        _SESSION_CACHE.cleanup()
        _SESSION_CACHE = None


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """How much of the run went into compiling solver code (it counts against CI)."""
    import json

    if _SESSION_CACHE is None:
        return
    infos = [json.loads(p.read_text()) for p in Path(_SESSION_CACHE.name).glob("*.json")]
    if infos:
        total = sum(float(i["build_time_s"]) for i in infos)
        names = ", ".join(sorted(f"{i['name']} {i['build_time_s']:.0f} s" for i in infos))
        terminalreporter.write_line(
            f"solver code compiled {len(infos)}x, {total:.0f} s in all: {names}"
        )


#: The mock flights of tests/test_sim_e2e.py (each backend with each autopilot flavour);
#: tests/test_report.py reads the first one's log.
SIM_FLIGHTS = (("pymavlink", "ardupilot"), ("pymavlink", "px4"), ("mavsdk", "px4"),
               ("mavsdk", "ardupilot"))  # fmt: skip
SIM_FLIGHT_SCRIPT_S = 16


@dataclass(frozen=True)
class SimFlight:
    out: Path
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture(scope="session")
def sim_flights(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], SimFlight]:
    """``cinepilot sim`` flown once per backend and flavour, two flights at a time.

    Each flight is its own set of processes on its own free loopback ports, and waits
    on its own events (engagement, the end of the script, touchdown), so two share the
    machine's two cores without changing what they assert; most of a flight is waiting
    (its start, the take-off, 16 s of script, the landing), and two at a time take half
    the wall time of one after the other.
    """

    def fly(combo: tuple[str, str]) -> SimFlight:
        backend, autopilot = combo
        out = tmp_path_factory.mktemp(f"sim-{backend}-{autopilot}") / "run"
        proc = subprocess.run(
            [sys.executable, "-m", "cinepilot", "sim", "--duration", str(SIM_FLIGHT_SCRIPT_S),
             "--no-frames", "--backend", backend, "--autopilot", autopilot, "--out", str(out)],
            capture_output=True, text=True, timeout=240, cwd=out.parent,
        )  # fmt: skip
        return SimFlight(out, proc.returncode, proc.stdout, proc.stderr)

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(SIM_FLIGHTS, pool.map(fly, SIM_FLIGHTS), strict=True))
