"""A tiny sd_notify(3) client: readiness, status, watchdog and stopping for systemd.

No dependency (libsystemd is not on every companion image) and never blocking: the
datagram socket is non-blocking, so a stalled or absent systemd costs a counted error,
never a stalled event loop. Without ``NOTIFY_SOCKET`` (run by hand, in tests, under the
simulator) every call is a no-op that returns False.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping
from dataclasses import dataclass

# sd_notify states are newline-separated assignments; this caps one datagram well below
# the socket's default buffer so a long status can never be the reason a send fails.
MAX_STATUS_CHARS = 1024


class NotifyConfigError(ValueError):
    """NOTIFY_SOCKET or WATCHDOG_USEC hold something this client cannot use."""


@dataclass(frozen=True)
class NotifyStats:
    sent: int
    errors: int
    last_error: str | None


def _address(value: str) -> str | bytes:
    """The AF_UNIX address of a NOTIFY_SOCKET value ('@' marks the abstract namespace)."""
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    # systemd >= 254 may hand out "vsock:CID:PORT" (VMs); a companion computer has no use
    # for it, and guessing would send our state somewhere else.
    raise NotifyConfigError(f"NOTIFY_SOCKET={value!r} is neither a path nor '@abstract'")


def parse_watchdog_usec(env: Mapping[str, str], pid: int) -> float | None:
    """The watchdog timeout [s] systemd set for process ``pid``, or None if none applies.

    ``WATCHDOG_PID``, when set, names the process the watchdog is meant for: a child that
    inherited the environment must not think it is watched.
    """
    raw = env.get("WATCHDOG_USEC")
    if raw is None or raw == "":
        return None
    owner = env.get("WATCHDOG_PID")
    if owner:
        try:
            if int(owner) != pid:
                return None
        except ValueError:
            raise NotifyConfigError(f"WATCHDOG_PID={owner!r} is not a process id") from None
    try:
        usec = int(raw)
    except ValueError:
        raise NotifyConfigError(f"WATCHDOG_USEC={raw!r} is not an integer") from None
    if usec <= 0:
        raise NotifyConfigError(f"WATCHDOG_USEC={raw!r} must be > 0")
    return usec / 1e6


class SdNotifier:
    """Sends sd_notify states to systemd. Build it once at start-up, in the main process.

    ``env``: the environment to read (default ``os.environ``); ``pid``: this process's id
    (default ``os.getpid()``), to honour ``WATCHDOG_PID``.
    """

    def __init__(self, env: Mapping[str, str] | None = None, pid: int | None = None) -> None:
        environ = os.environ if env is None else env
        self._pid = os.getpid() if pid is None else pid
        self._sent = 0
        self._errors = 0
        self._last_error: str | None = None
        self._socket: socket.socket | None = None
        self._address: str | bytes | None = None
        # A malformed environment must not stop the flight companion from starting: it is
        # counted and the client stays disabled (or without watchdog), as when unset.
        try:
            self._watchdog_timeout_s = parse_watchdog_usec(environ, self._pid)
        except NotifyConfigError as exc:
            self._watchdog_timeout_s = None
            self._count(exc)
        value = environ.get("NOTIFY_SOCKET", "")
        if value:
            try:
                self._address = _address(value)
                sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            except (NotifyConfigError, OSError) as exc:
                self._count(exc)
            else:
                sock.setblocking(False)
                self._socket = sock

    @property
    def enabled(self) -> bool:
        """True when systemd is listening (NOTIFY_SOCKET was set)."""
        return self._socket is not None

    @property
    def stats(self) -> NotifyStats:
        return NotifyStats(self._sent, self._errors, self._last_error)

    def watchdog_timeout_s(self) -> float | None:
        """The watchdog timeout [s] (WatchdogSec=), or None if no watchdog is set."""
        return self._watchdog_timeout_s

    def watchdog_interval_s(self) -> float | None:
        """How often to send WATCHDOG=1 [s]: half the timeout, as sd_watchdog_enabled(3)
        recommends, so one late ping is not yet a kill. None if no watchdog is set."""
        if self._watchdog_timeout_s is None:
            return None
        return self._watchdog_timeout_s / 2.0

    def notify(self, *assignments: str) -> bool:
        """Send ``KEY=value`` assignments in one datagram; True if it was sent.

        Never raises for socket errors (counted in :attr:`stats`); raises
        :class:`NotifyConfigError` for an assignment that is not ``KEY=value``.
        """
        for item in assignments:
            key, sep, _ = item.partition("=")
            if not sep or not key or "\n" in item:
                raise NotifyConfigError(f"not a single KEY=value assignment: {item!r}")
        if self._socket is None or self._address is None or not assignments:
            return False
        try:
            self._socket.sendto("\n".join(assignments).encode(), self._address)
        except OSError as exc:  # EAGAIN (systemd busy), ENOENT/ECONNREFUSED (gone)
            self._count(exc)
            return False
        self._sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        """READY=1: start-up is complete (Type=notify waits for it)."""
        extra = () if status is None else (_status(status),)
        return self.notify("READY=1", *extra)

    def status(self, text: str) -> bool:
        """STATUS=...: one line shown by ``systemctl status``."""
        return self.notify(_status(text))

    def watchdog(self) -> bool:
        """WATCHDOG=1: the main loop is alive. Send it from the loop itself, not a thread,
        so a stuck loop is what the watchdog catches."""
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str | None = None) -> bool:
        """STOPPING=1: shutdown has begun (systemd stops waiting for watchdog pings)."""
        extra = () if status is None else (_status(status),)
        return self.notify("STOPPING=1", *extra)

    def _count(self, exc: Exception) -> None:
        self._errors += 1
        self._last_error = f"{type(exc).__name__}: {exc}"

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def __enter__(self) -> SdNotifier:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _status(text: str) -> str:
    # A newline would start a new assignment: a status text must not be able to say READY=1.
    flat = " ".join(text.split())
    return f"STATUS={flat[:MAX_STATUS_CHARS]}"
