"""The real autopilot firmware as the simulator's vehicle: ArduCopter SITL and PX4 SITL (SIH).

A firmware folder holds the firmware's own ``start.sh RUN_DIR [INSTANCE]`` (see
``../shared/sitl/*/SOURCE.md`` for what those builds are and how they behave): it lays out
``RUN_DIR``, starts the firmware in the background bound to 127.0.0.1 only and writes its
pid to ``RUN_DIR/pid``. This module picks an instance whose loopback ports are free, says
how to reach it, and stops it by that pid.

Ports per instance ``i`` (from the firmware's start scripts):
- ArduPilot: MAVLink on TCP 127.0.0.1:(5760 + 10 i) (SERIAL0), +2 and +3 (SERIAL1/2);
  the system id stays 1.
- PX4: sends the offboard/API link to UDP 127.0.0.1:(14540 + i) from 14580 + i, the
  ground link from 18570 + i; its system id is i + 1.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

KINDS = ("ardupilot", "px4")
ENV = {"ardupilot": "CINEPILOT_ARDUPILOT_SITL", "px4": "CINEPILOT_PX4_SITL"}
_LOOPBACK = "127.0.0.1"
#: The linear drag per unit mass of PX4 SITL's airframe, 1/s: SIH's SIH_KDV 1 N/(m/s) on
#: SIH_MASS 1 kg, PX4 v1.16.2's defaults, which start.sh leaves as they are. Sent a setpoint
#: ramp to 1.3 m/s (and 4 m/s) with position, velocity and acceleration, PX4 SITL flew
#: 0.6 m (1.6 m) behind it and overshot the stop by 0.5 m (1.1 m): the drag is taken up by
#: the velocity integrator only. `cinepilot sim --autopilot px4-sitl` sets it as
#: vehicle.drag_1_s.
PX4_SIH_DRAG_1_S = 1.0


class FirmwareError(RuntimeError):
    """The firmware is not where it was looked for, or did not start."""


def find_firmware(kind: str, path: Path | str | None = None) -> Path:
    """The firmware folder for ``kind``: ``path``, else ``$CINEPILOT_<KIND>_SITL``.

    Raises :class:`FirmwareError` naming the option and the environment variable.
    """
    if kind not in KINDS:
        raise FirmwareError(f"firmware kind {kind!r}: choose one of {', '.join(KINDS)}")
    where = path if path is not None else os.environ.get(ENV[kind])
    if not where:
        raise FirmwareError(
            f"no {kind} firmware given: pass --firmware DIR or set ${ENV[kind]} to the folder "
            f"that holds its start.sh (e.g. ../shared/sitl/{kind}; README 'Real firmware')"
        )
    folder = Path(where).expanduser().resolve()
    if not (folder / "start.sh").is_file():
        raise FirmwareError(
            f"{kind} firmware: {folder} has no start.sh (from --firmware or ${ENV[kind]}); "
            "point it at the folder with the firmware's start.sh"
        )
    return folder


def _port_free(port: int, sock_type: socket.SocketKind) -> bool:
    """Whether a loopback port of that socket type (TCP or UDP) can be bound now."""
    with socket.socket(socket.AF_INET, sock_type) as s:
        try:
            s.bind((_LOOPBACK, port))
        except OSError:
            return False
    return True


def ports(kind: str, instance: int) -> tuple[int, ...]:
    """The loopback ports instance ``instance`` of ``kind`` uses (the first is MAVLink's)."""
    if kind == "ardupilot":
        base = 5760 + 10 * instance
        return (base, base + 2, base + 3)
    return (14540 + instance, 14580 + instance, 18570 + instance)


def free_instance(kind: str, first: int = 1, last: int = 30) -> int:
    """An instance number whose ports are all free on 127.0.0.1 (0 is left to users)."""
    # ArduPilot's SITL serves MAVLink over TCP, PX4's over UDP.
    sock_type = socket.SOCK_STREAM if kind == "ardupilot" else socket.SOCK_DGRAM
    for instance in range(first, last + 1):
        if all(_port_free(p, sock_type) for p in ports(kind, instance)):
            return instance
    raise FirmwareError(f"no free {kind} SITL instance in {first}..{last} on {_LOOPBACK}")


@dataclass
class FirmwareProcess:
    """One running firmware instance; stop it with :meth:`stop` (idempotent)."""

    kind: str
    folder: Path
    run_dir: Path
    instance: int
    pid: int
    #: The shell that ran start.sh and waits on the firmware: the firmware's parent for as
    #: long as it runs (ArduPilot's SITL exits when the parent it saw at boot is gone).
    launcher: subprocess.Popen[bytes] | None = field(default=None, repr=False, compare=False)

    @property
    def connection(self) -> str:
        """The pymavlink connection string cinepilot uses to reach it."""
        port = ports(self.kind, self.instance)[0]
        if self.kind == "ardupilot":
            return f"tcp:{_LOOPBACK}:{port}"
        return f"udpin:{_LOOPBACK}:{port}"

    @property
    def system_id(self) -> int:
        return 1 if self.kind == "ardupilot" else self.instance + 1

    @property
    def log_path(self) -> Path:
        return self.run_dir / ("sitl.log" if self.kind == "ardupilot" else "px4.log")

    def alive(self) -> bool:
        try:
            os.kill(self.pid, 0)
        except OSError:
            return False
        return True

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM by pid, then SIGKILL after ``timeout_s``."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)
            deadline = time.monotonic() + timeout_s
            while self.alive() and time.monotonic() < deadline:
                # The firmware is not our child (start.sh backgrounds it): poll its pid.
                time.sleep(0.1)
                with contextlib.suppress(ChildProcessError):
                    os.waitpid(self.pid, os.WNOHANG)
            if not self.alive():
                break
        if self.launcher is not None:
            _reap(self.launcher, timeout_s)  # its wait returns once the firmware is gone


def _reap(launcher: subprocess.Popen[bytes], timeout_s: float) -> None:
    """Wait for the launcher shell to exit (killed after ``timeout_s``)."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        launcher.wait(timeout=timeout_s)
    if launcher.poll() is None:
        launcher.kill()
        launcher.wait()


_STARTED = "cinepilot: start.sh done"
#: Runs start.sh in this shell (``$0`` is its path, for the folder it finds itself in),
#: says so, lets go of the output pipe and waits on the firmware it backgrounded.
_LAUNCHER = f'. "$0" "$@"; echo "{_STARTED}"; exec >/dev/null 2>&1; wait'


def start_firmware(kind: str, folder: Path, run_dir: Path, instance: int | None = None,
                   timeout_s: float = 90.0) -> FirmwareProcess:  # fmt: skip
    """Run the firmware's ``start.sh RUN_DIR INSTANCE``; its pid is read from RUN_DIR/pid.

    start.sh backgrounds the firmware and exits; run as is, the firmware's parent is a
    shell that is gone a moment later. ArduPilot's SITL reads its parent's pid at boot and
    exits (status 1, no message) as soon as that process is gone ("make sure we die if our
    parent dies", AP_HAL_SITL/SITL_State.cpp): a race that start.sh mostly wins, and one
    CI flight in ten or so lost (the firmware gone 0.1 s after it listened, the link
    refused). So start.sh runs inside a shell that then waits on the firmware: the
    firmware's parent lives exactly as long as it does (:attr:`FirmwareProcess.launcher`).
    """
    instance = free_instance(kind) if instance is None else instance
    run_dir = run_dir.resolve()
    launcher = subprocess.Popen(
        ["bash", "-c", _LAUNCHER, str(folder / "start.sh"), str(run_dir), str(instance)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
    )
    output = _read_until_closed(launcher, timeout_s)
    pid_file = run_dir / "pid"
    if _STARTED not in output or not pid_file.is_file():
        if pid_file.is_file():  # started, then failed or timed out: not left running
            with contextlib.suppress(ValueError, ProcessLookupError):
                os.kill(int(pid_file.read_text().strip()), signal.SIGKILL)
        _reap(launcher, 5.0)
        raise FirmwareError(
            f"{kind} firmware did not start (exit {launcher.returncode}): {output.strip()[-500:]}"
        )
    proc = FirmwareProcess(
        kind, folder, run_dir, instance, int(pid_file.read_text().strip()), launcher
    )
    if kind == "ardupilot":
        _wait_listening(proc, ports(kind, instance)[0], timeout_s)
    if not proc.alive():
        proc.stop()
        raise FirmwareError(f"{kind} firmware exited at start; see {proc.log_path}")
    return proc


def _read_until_closed(proc: subprocess.Popen[bytes], timeout_s: float) -> str:
    """What ``proc`` writes until it closes its output (or ``timeout_s`` passes)."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([fd], [], [], left)
        if not ready:
            break
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        chunks.append(chunk)
    proc.stdout.close()
    return b"".join(chunks).decode(errors="replace")


def _listening(port: int) -> bool | None:
    """Whether something listens on TCP 127.0.0.1:``port`` (None: cannot tell here).

    Read from /proc/net/tcp rather than by connecting: ArduPilot's SERIAL0 serves one
    client, and a probe connection that it accepted and lost can leave it not listening.
    """
    try:
        table = Path("/proc/net/tcp").read_text()
    except OSError:
        return None
    want = f"0100007F:{port:04X}"
    for line in table.splitlines()[1:]:
        fields = line.split()
        if len(fields) > 3 and fields[1] == want and fields[3] == "0A":  # 0A: LISTEN
            return True
    return False


def _wait_listening(proc: FirmwareProcess, port: int, timeout_s: float) -> None:
    """Wait until ArduPilot's SERIAL0 listens on TCP (~0.1 s after it starts)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.alive():
        state = _listening(port)
        if state is None or state:
            return  # no /proc to look in: the link's own connection attempt will say
        time.sleep(0.1)  # polling a port that is not there yet: nothing to wait on
    raise FirmwareError(f"{proc.kind} firmware: nothing listens on {_LOOPBACK}:{port}; "
                        f"see {proc.log_path}")  # fmt: skip
