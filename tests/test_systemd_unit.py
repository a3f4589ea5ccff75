"""The shipped systemd unit: required directives, and systemd-analyze verify where present."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "cinepilot.service"
EXEC_START = "/opt/cinepilot/venv/bin/cinepilot run -c /etc/cinepilot/cinepilot.toml"


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """systemd's INI dialect: repeated keys accumulate, '#'/';' comments, '\\' continues."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    pending = ""
    for raw in text.splitlines():
        line = pending + raw.strip()
        pending = ""
        if line.endswith("\\"):
            pending = line[:-1] + " "
            continue
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        key, sep, value = line.partition("=")
        if current is None or not sep:
            raise ValueError(f"not a unit file line: {raw!r}")
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


@pytest.fixture(scope="module")
def unit() -> dict[str, dict[str, list[str]]]:
    return parse_unit(UNIT.read_text())


def _one(section: dict[str, list[str]], key: str) -> str:
    values = section.get(key)
    assert values is not None, f"{key}= missing"
    assert len(values) == 1, f"{key}= set {len(values)} times"
    return values[0]


def test_service_directives(unit: dict[str, dict[str, list[str]]]) -> None:
    service = unit["Service"]
    expected = {
        "Type": "notify",
        "NotifyAccess": "main",
        "ExecStart": EXEC_START,
        "WatchdogSec": "3",
        "Restart": "on-failure",
        "RestartSec": "2",
        "User": "cinepilot",
        "SupplementaryGroups": "dialout",
        "NoNewPrivileges": "yes",
        "ProtectSystem": "strict",
        "ProtectHome": "yes",
        "PrivateTmp": "yes",
        "ReadWritePaths": "/var/log/cinepilot",
        "LogsDirectory": "cinepilot",
        "StateDirectory": "cinepilot",
        "ProtectKernelTunables": "yes",
        "ProtectControlGroups": "yes",
        "LockPersonality": "yes",
        "KillSignal": "SIGTERM",
    }
    for key, value in expected.items():
        assert _one(service, key) == value, key
    families = _one(service, "RestrictAddressFamilies").split()
    assert sorted(families) == ["AF_INET", "AF_INET6", "AF_NETLINK", "AF_UNIX"]
    assert float(_one(service, "TimeoutStopSec")) > 0
    assert unit["Install"]["WantedBy"] == ["multi-user.target"]


def test_hardening_that_would_break_the_vehicle_link_is_absent(
    unit: dict[str, dict[str, list[str]]],
) -> None:
    service = unit["Service"]
    for key in ("MemoryDenyWriteExecute", "PrivateDevices", "ProtectClock", "PrivateUsers"):
        assert key not in service, f"{key}= breaks the solver JIT or the serial link"
    assert "MemoryDenyWriteExecute" in UNIT.read_text()  # ... and the unit says why


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze missing")
def test_systemd_analyze_verify(tmp_path: Path) -> None:
    true = shutil.which("true")
    assert true is not None
    # verify insists that ExecStart= exists; everything else is checked as shipped.
    copy = tmp_path / "cinepilot.service"
    copy.write_text(UNIT.read_text().replace(EXEC_START, f"{true} run"))
    result = subprocess.run(
        ["systemd-analyze", "verify", str(copy)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    about_us = [line for line in result.stderr.splitlines() if "cinepilot.service" in line]
    assert result.returncode == 0, result.stderr
    assert about_us == [], "\n".join(about_us)  # unknown keys and bad values only warn
