"""Flights against the real autopilot firmware: ArduCopter SITL and PX4 SITL (SIH).

Each runs ``cinepilot sim --autopilot <kind>-sitl`` unattended on loopback: the firmware
boots, cinepilot waits until it can arm (ArduPilot's EKF needs ~40 s), arms, takes off,
engages, flies a shortened script and lands. They run whenever the firmware is there
(``$CINEPILOT_ARDUPILOT_SITL`` / ``$CINEPILOT_PX4_SITL``, set by ``.ci/run`` to
``../shared/sitl/*`` when those exist) and skip with the reason otherwise.

What they assert is what the firmware showed wrong before: start-up by itself, the
camera attitude read in the right frame (a servo mount's report is body-frame: read as
the protocol says, the camera would roll with the airframe), the vehicle's own altitude
and distance to the people within the limits, a clean landing, and a named vehicle when
the configured system id is not the one heard.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cinepilot.evaluation.from_log import read_contents
from cinepilot.recorder import channels as ch
from sitl import firmware as fw

SCRIPT_S = 20.0  # seq. 2 and the start of seq. 3: engagement, a transition, the landing


def firmware_or_skip(kind: str) -> Path:
    try:
        return fw.find_firmware(kind)
    except fw.FirmwareError as exc:
        pytest.skip(f"real {kind} firmware not available: {exc}")


def fly(kind: str, out: Path) -> dict:  # type: ignore[type-arg]
    folder = firmware_or_skip(kind)
    cmd = [sys.executable, "-m", "cinepilot", "sim", "--autopilot", f"{kind}-sitl",
           "--firmware", str(folder), "--duration", str(SCRIPT_S), "--out", str(out),
           "--no-frames"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=540, check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert "error" not in summary, summary
    return summary  # type: ignore[no-any-return]


def check_flight(summary: dict, out: Path) -> None:  # type: ignore[type-arg]
    # Started by itself and flew the script engaged (the firmware's own takeoff and
    # landing are outside the script's window).
    assert summary["first_engaged_s"] is not None
    assert summary["engaged_fraction"] >= 0.9
    assert summary["setpoints_sent"] > 10 * SCRIPT_S
    assert summary["gimbal_commands_sent"] > 10 * SCRIPT_S
    vehicle = summary["vehicle"]
    # The vehicle's own altitude and distance, not only the setpoints': floor 1 m - 0.25.
    assert vehicle["below_floor_m"] <= 0.25
    assert vehicle["outside_geofence_m"] == 0.0
    assert summary["min_target_distance_m"] >= 2.0
    contents = read_contents(Path(summary["flight_log"]))
    events = [e for _, e in contents.channel(ch.EVENTS)]
    texts = [f"{e.get('kind')}: {e.get('text')}" for e in events]
    assert any("ready to arm" in t for t in texts), texts
    assert any(t.startswith("land: ") and "ACCEPTED" in t for t in texts), texts
    assert not any(t.startswith("link: ") for t in texts), texts  # the vehicle is the one
    # The camera's roll is the gimbal's, not the airframe's: read as the flags say, a servo
    # mount's body-frame report made the camera roll by minus the vehicle's roll. (Away
    # from a camera looking straight down, where roll and yaw are not defined apart; a
    # servo mount's own lean compensation is approximate, so some roll remains.)
    states = [s for _, s in contents.channel(ch.VEHICLE_STATE)
              if s.get("mode") == "guided" and s.get("camera_rpy_rad")
              and s["camera_rpy_rad"][1] > -1.1]  # fmt: skip
    assert len(states) > 50
    cam_roll = np.array([s["camera_rpy_rad"][0] for s in states])
    vehicle_roll = np.array([s["attitude_rpy_rad"][0] for s in states])
    rms = lambda a: float(np.sqrt(np.mean(a**2)))  # noqa: E731
    assert rms(cam_roll) < 0.5 * rms(vehicle_roll) or rms(cam_roll) < 0.03
    assert rms(cam_roll + vehicle_roll) > rms(cam_roll)  # not the mirror of the airframe
    # Every command that left was finite (the link refuses others before the wire).
    for _, sp in contents.channel(ch.COMMANDS_SETPOINT):
        assert np.all(np.isfinite(sp["position_ned_m"] + sp["velocity_ned_m_s"]))


@pytest.mark.timeout(600)
def test_ardupilot_firmware_flies_the_script_unattended(tmp_path: Path) -> None:
    summary = fly("ardupilot", tmp_path / "ardupilot")
    check_flight(summary, tmp_path)
    contents = read_contents(Path(summary["flight_log"]))
    texts = [str(e.get("text")) for _, e in contents.channel(ch.EVENTS)]
    # It said what it waited for while the EKF came up, and armed only after.
    assert any("waiting" in t and "EKF" in t for t in texts), texts


@pytest.mark.timeout(600)
def test_px4_firmware_flies_the_script_unattended(tmp_path: Path) -> None:
    summary = fly("px4", tmp_path / "px4")
    check_flight(summary, tmp_path)


@pytest.mark.timeout(120)
def test_px4_firmware_heard_under_another_system_id_is_named(tmp_path: Path) -> None:
    folder = firmware_or_skip("px4")
    instance = fw.free_instance("px4", first=3)
    proc = fw.start_firmware("px4", folder, tmp_path / "px4", instance)
    try:
        from cinepilot.adapters.vehicle import LinkSettings, identity_problem, open_vehicle_link

        async def body() -> str | None:
            settings = LinkSettings(connection=proc.connection, flavour="px4", target_system=1)
            link = open_vehicle_link("pymavlink", settings)
            await link.start()
            try:
                t = await link.wait_for(lambda t: identity_problem(t, settings) is not None, 30)
                return identity_problem(t, settings)
            finally:
                await link.close()

        problem = asyncio.run(body())
        assert problem is not None
        assert f"system {proc.system_id} component 1 (PX4" in problem
        assert f"target_system_id = {proc.system_id}" in problem
    finally:
        proc.stop()
    assert not proc.alive()


@pytest.mark.timeout(120)
def test_ardupilot_firmware_keeps_the_parent_it_booted_with(tmp_path: Path) -> None:
    """ArduPilot's SITL exits when the parent it saw at boot is gone: started by start.sh
    alone (which backgrounds it and exits), it died at boot in about one start in ten (a CI
    flight lost: the link refused 2 s after the port listened). Its parent must be the
    launcher that waits on it, alive for as long as the firmware runs."""
    folder = firmware_or_skip("ardupilot")
    proc = fw.start_firmware("ardupilot", folder, tmp_path / "ardupilot")
    try:
        assert proc.launcher is not None and proc.launcher.poll() is None
        status = Path(f"/proc/{proc.pid}/status").read_text()
        parent = int(next(ln.split()[1] for ln in status.splitlines() if ln.startswith("PPid:")))
        assert parent == proc.launcher.pid
        from cinepilot.adapters.vehicle import LinkSettings, open_vehicle_link

        async def heard() -> bool:
            settings = LinkSettings(connection=proc.connection, flavour="ardupilot")
            link = open_vehicle_link("pymavlink", settings)
            await link.start()
            try:
                await link.wait_for(lambda t: t.heartbeat_s is not None, 30)
                return True
            finally:
                await link.close()

        assert asyncio.run(heard())
        assert proc.alive() and proc.launcher.poll() is None
    finally:
        proc.stop()
    assert not proc.alive()
    assert proc.launcher.poll() is not None  # the launcher's wait returned


def test_a_start_script_that_fails_is_a_clear_error_and_leaves_nothing_running(
    tmp_path: Path,
) -> None:
    folder = tmp_path / "fake"
    folder.mkdir()
    # Starts a "firmware" (a sleep), writes its pid, then fails as a start.sh can.
    (folder / "start.sh").write_text(
        'set -eu\nRUN=$1\nmkdir -p "$RUN"\nsleep 600 > /dev/null 2>&1 < /dev/null &\n'
        'echo $! > "$RUN/pid"\necho "px4 exited at start" >&2\nexit 3\n'
    )
    with pytest.raises(fw.FirmwareError, match=r"did not start \(exit 3\): px4 exited at start"):
        fw.start_firmware("px4", folder, tmp_path / "run", instance=29)
    pid = int((tmp_path / "run" / "pid").read_text())

    def gone() -> bool:
        try:
            return "zombie" in Path(f"/proc/{pid}/status").read_text()
        except OSError:
            return True

    # SIGKILLed by start_firmware (delivery is asynchronous: wait for it, bounded).
    deadline = time.monotonic() + 10.0
    while not gone() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert gone(), "the started process was left running"


def test_missing_firmware_is_a_clear_error(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in fw.ENV.values()}
    cmd = [sys.executable, "-m", "cinepilot", "sim", "--autopilot", "px4-sitl", "--out",
           str(tmp_path)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=env, check=False)
    assert done.returncode == 2
    assert "--firmware" in done.stderr and "CINEPILOT_PX4_SITL" in done.stderr
    with pytest.raises(fw.FirmwareError, match=r"no start\.sh"):
        fw.find_firmware("ardupilot", tmp_path)
