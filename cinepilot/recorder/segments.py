"""A log's files on disk: numbered segments, opened exclusively, made durable by fsync.

Files are never overwritten (:func:`open_exclusive`), and durability is a policy
(:class:`FsyncMode`) carried out by a :class:`Syncer`, inline or on a worker thread, so an
``fdatasync`` on a slow SD card never stalls the event loop.
"""

from __future__ import annotations

import os
import queue
import re
import threading
from enum import Enum
from io import BufferedWriter
from pathlib import Path
from typing import IO, Any

from cinepilot.recorder.errors import RecorderError


class FsyncMode(str, Enum):
    """How the recorder makes flushed data durable against a power cut.

    ``BACKGROUND`` (default): ``fdatasync`` on a worker thread, because on an SD card it
    can take tens of milliseconds and the event loop must keep streaming setpoints.
    ``INLINE``: in the flush itself (simple, for tests and fast disks). ``OFF``: page cache
    only; still safe against a process crash, not against power loss.
    """

    BACKGROUND = "background"
    INLINE = "inline"
    OFF = "off"


def segment_path(path: Path, index: int) -> Path:
    """Path of segment ``index`` of the log started at ``path`` (0 is ``path`` itself)."""
    if index == 0:
        return path
    return path.with_name(f"{path.stem}.{index:03d}{path.suffix}")


def segment_paths(path: Path) -> list[Path]:
    """The existing segments of the log started at ``path``, oldest first."""
    pattern = re.compile(re.escape(path.stem) + r"\.(\d{3,})" + re.escape(path.suffix) + "$")
    numbered: list[tuple[int, Path]] = []
    if path.parent.is_dir():
        for candidate in path.parent.iterdir():
            match = pattern.match(candidate.name)
            if match:
                numbered.append((int(match.group(1)), candidate))
    found = [p for _, p in sorted(numbered)]
    return [path, *found] if path.exists() else found


class Syncer:
    """Makes flushed data durable, inline or on a worker thread (see :class:`FsyncMode`).

    Jobs run in submission order, and a retired file is closed by the job runner, so a
    file is never closed under an ``fdatasync`` still queued for it.
    """

    def __init__(self, mode: FsyncMode) -> None:
        self.mode = mode
        self.fsyncs = 0
        self.errors = 0
        self.last_error: str | None = None
        self._sync_queued = False
        self._jobs: queue.SimpleQueue[tuple[str, Any] | None] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        if mode is FsyncMode.BACKGROUND:
            self._thread = threading.Thread(target=self._run, name="flight-log-fsync", daemon=True)
            self._thread.start()

    def sync(self, fd: int) -> None:
        if self.mode is FsyncMode.OFF:
            return
        if self._thread is None:
            self._do("sync", fd)
        elif not self._sync_queued:  # a queued, not yet started sync covers newer data too
            self._sync_queued = True
            self._jobs.put(("sync", fd))

    def sync_dir(self, directory: Path) -> None:
        """Persist a new file's directory entry; without it a power cut can lose the file."""
        self._submit("dir", directory)

    def retire(self, file: IO[bytes]) -> None:
        """Sync (unless OFF) and close ``file``; the caller must not touch it any more."""
        self._submit("close", file)

    def stop(self) -> None:
        """Run every queued job, then end the worker."""
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join()
            self._thread = None

    def _submit(self, kind: str, arg: Any) -> None:
        if self._thread is None:
            self._do(kind, arg)
        else:
            self._jobs.put((kind, arg))

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            if job[0] == "sync":
                self._sync_queued = False  # before the sync: later data needs a new one
            self._do(*job)

    def _do(self, kind: str, arg: Any) -> None:
        try:
            if kind == "sync":
                self._fdatasync(arg)
            elif kind == "dir":
                if self.mode is not FsyncMode.OFF:
                    fd = os.open(arg, os.O_RDONLY)
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)
            else:
                try:
                    if self.mode is not FsyncMode.OFF:
                        self._fdatasync(arg.fileno())
                finally:
                    arg.close()
        except OSError as exc:
            self.errors += 1
            self.last_error = f"fsync: {exc}"

    def _fdatasync(self, fd: int) -> None:
        # fdatasync skips the inode's timestamps but still persists the size, which is
        # all a reader needs; macOS has only fsync.
        (getattr(os, "fdatasync", None) or os.fsync)(fd)
        self.fsyncs += 1


def open_exclusive(path: Path) -> BufferedWriter:
    """Create ``path`` for writing; never truncate an existing log."""
    file = open(path, "xb")  # noqa: SIM115 - the recorder owns it across calls
    if not isinstance(file, BufferedWriter):  # pragma: no cover - open("xb") always is
        raise RecorderError(f"unexpected file object for {path}")
    return file
