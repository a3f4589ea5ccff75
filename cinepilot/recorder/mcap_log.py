"""Crash-safe MCAP flight recorder: JSON messages on JSON-schema channels (Foxglove opens it).

Why the file stays readable after a SIGKILL or a power cut
---------------------------------------------------------
An MCAP file gets its summary and footer only when it is closed, so a killed process leaves
a file without them. The recorder is built so that such a file is still a valid *prefix* of
an MCAP data section:

- messages go into small chunks (zstd, CRC-protected), and every ``flush_interval_s`` the
  chunk in progress is closed and written out with ``write(2)``. From then on a SIGKILL loses
  nothing: the bytes are in the page cache. A chunk is a single record, so a write torn by
  the kill leaves at most one incomplete record at the end of the file;
- the file is also ``fdatasync``-ed after each flush (on a worker thread by default, see
  :class:`FsyncMode`), which is what protects the log against a pulled battery;
- :func:`read_log` reads a closed file through its index (``mcap.reader.make_reader``) and
  an unfinished one by scanning records from the start, stopping at the first record that
  is incomplete, zero-filled (what ext4 can leave after a power cut) or fails its CRC.

So a crash loses at most the last ``flush_interval_s`` of messages (plus one flush's write
time), provided writes keep coming or the daemon calls :meth:`FlightRecorder.flush_if_due`
from a timer; the flush is driven by the injected clock, never by a sleep.

A long flight cannot fill the disk: a segment is closed (with its footer) before it would
exceed ``max_bytes`` and the next one is numbered ``<stem>.001<suffix>``, ``.002`` ...;
with ``max_segments`` the oldest segments are deleted beyond that count (a black box keeps
the most recent data). Files are never overwritten: after a crash and a restart the log of
the crashed run is still there.

I/O errors while flying (disk full, SD card gone) are counted in :attr:`FlightRecorder.stats`
and never raised into the control loop; the recorder retries with a new segment later.
Programming errors (unknown channel, a payload that is not JSON) raise at once.

Besides the JSON channels, a log may carry *encoded* channels (``encoded_channels``):
messages already serialised by their producer, e.g. Foxglove's well-known protobuf
schemas (:mod:`cinepilot.recorder.foxglove`), written with :meth:`FlightRecorder.write_encoded`.
They get the same chunks, flushes and rotation; :func:`read_log` returns the JSON
channels only (read the others with ``mcap``'s own readers and decoders).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import re
import struct
import threading
import time
import zlib
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, is_dataclass
from enum import Enum
from io import BufferedWriter, BytesIO
from pathlib import Path
from typing import IO, Any, NamedTuple

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from cinepilot.recorder.channels import DEFAULT_CHANNELS

MCAP_MAGIC = b"\x89MCAP0\r\n"
DEFAULT_MAX_BYTES = 128 * 1024 * 1024
MIN_MAX_BYTES = 64 * 1024
# A chunk is also closed when it holds this much, so one flush never writes megabytes and
# a burst (a long plan every tick) cannot make the crash-loss window exceed the interval.
CHUNK_BYTES = 256 * 1024
# After an I/O error, try a fresh segment this much later [s]: a full disk rarely heals
# at once, and retrying on every write would cost a failed open() per message.
IO_RETRY_S = 5.0
# Records longer than this in an unfinished file are garbage (a torn length field): our
# chunks are ~CHUNK_BYTES, so nothing legitimate comes near it.
_SCAN_RECORD_LIMIT = 64 * 1024 * 1024
# Bytes a message adds beyond its payload: the Message record (opcode, length, channel id,
# sequence, two times) inside the chunk, and its MessageIndex entry (time, offset).
_MESSAGE_OVERHEAD = 9 + 2 + 4 + 8 + 8 + 16
# A chunk's own record header plus its ChunkIndex in the summary, for up to all channels.
_CHUNK_OVERHEAD = 64
_CHUNK_INDEX_PER_CHANNEL = 10 + 15  # offset-map entry + MessageIndex record header
_NO_AUTO_CHUNK = 1 << 62  # the recorder closes chunks itself, so it knows their count


class RecorderError(RuntimeError):
    """Base of the recorder's errors."""


class RecorderConfigError(RecorderError, ValueError):
    """Invalid recorder settings or channel definitions."""


class UnknownChannelError(RecorderError, LookupError):
    """A write to a channel that was not declared when the recorder was created."""

    def __init__(self, channel: str, known: list[str]) -> None:
        super().__init__(f"unknown channel {channel!r}; declared channels: {', '.join(known)}")
        self.channel = channel


class PayloadError(RecorderError, ValueError):
    """A payload or stamp that cannot be logged (not JSON, missing required fields)."""


class RecorderClosedError(RecorderError):
    """A write after :meth:`FlightRecorder.close`."""


class LogExistsError(RecorderError, FileExistsError):
    """The log file (or one of its numbered segments) exists: logs are never overwritten."""


class LogFormatError(RecorderError, ValueError):
    """The file is not an MCAP log (bad magic) or its closed index is corrupt."""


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


@dataclass(frozen=True)
class RecorderStats:
    """Counters of a recorder, for the ``/health`` channel."""

    messages: int
    dropped: int  # messages not logged because the log was failing
    flushes: int
    fsyncs: int
    io_errors: int
    segments_opened: int
    segments_deleted: int
    last_error: str | None


class LogMessage(NamedTuple):
    """One logged message: topic, log time [s] and the decoded JSON payload."""

    channel: str
    stamp_s: float
    payload: dict[str, Any]


@dataclass(frozen=True)
class _ChannelSpec:
    topic: str
    schema_name: str
    schema_data: bytes
    required: frozenset[str]
    schema_encoding: str = "jsonschema"
    message_encoding: str = "json"


@dataclass(frozen=True)
class EncodedSchema:
    """A channel whose messages arrive serialised: its schema and both encodings (MCAP's
    names, e.g. ``"protobuf"`` schema and message encoding with a FileDescriptorSet)."""

    name: str
    encoding: str
    data: bytes
    message_encoding: str


# --------------------------------------------------------------------------- encoding


def _default(value: Any) -> Any:
    # numpy arrays and scalars (duck-typed so numpy stays optional), mappings, dataclasses.
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Mapping):
        return dict(value)
    if is_dataclass(value) and not isinstance(value, type):
        return asdict(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"), default=_default)


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(item) for item in value]
    if isinstance(value, (str, int, bool)) or value is None:
        return value
    return _finite(_default(value))


def encode_payload(payload: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON of ``payload``; NaN and ±inf become ``null``.

    Raises :class:`PayloadError` if it is not a mapping or holds something JSON cannot carry.
    """
    if not isinstance(payload, Mapping):
        raise PayloadError(f"payload must be a mapping, got {type(payload).__name__}")
    try:
        return _ENCODER.encode(payload).encode()
    except ValueError:
        pass  # a non-finite float (or a cycle): the slow path below tells them apart
    except TypeError as exc:
        raise PayloadError(f"payload is not JSON serialisable: {exc}") from None
    try:
        return _ENCODER.encode(_finite(payload)).encode()
    except (ValueError, TypeError, RecursionError) as exc:
        raise PayloadError(f"payload is not JSON serialisable: {exc}") from None


def _stamp_ns(stamp_s: float) -> int:
    if not isinstance(stamp_s, (int, float)) or not math.isfinite(stamp_s) or stamp_s < 0.0:
        raise PayloadError(f"stamp_s must be a finite number >= 0, got {stamp_s!r}")
    return round(stamp_s * 1e9)


# --------------------------------------------------------------------------- segments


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


class _Syncer:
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


def _open_exclusive(path: Path) -> BufferedWriter:
    """Create ``path`` for writing; never truncate an existing log."""
    file = open(path, "xb")  # noqa: SIM115 - the recorder owns it across calls
    if not isinstance(file, BufferedWriter):  # pragma: no cover - open("xb") always is
        raise RecorderError(f"unexpected file object for {path}")
    return file


# --------------------------------------------------------------------------- recorder


class FlightRecorder:
    """Writes the flight log; cheap enough to call from the event loop at 100+ msg/s.

    ``path``: the first segment's file (must not exist, nor its numbered segments).
    ``channels``: topic -> JSON schema; the schema's ``title`` names it, its top-level
    ``required`` keys are checked on every write. ``flush_interval_s``: the most a crash
    may lose [s]. ``clock``: a monotonic clock [s] that schedules the flushes (injected so
    tests need no sleeps). ``max_bytes``: size cap of one segment [bytes];
    ``max_segments``: how many segments to keep (None: all); a single message larger than
    the cap gets a segment of its own. ``fsync``: see :class:`FsyncMode`; ``compress``:
    zstd chunks (JSON shrinks ~10x). ``metadata``: written as an
    MCAP metadata record named ``cinepilot`` at the start of every segment.
    """

    def __init__(
        self,
        path: Path,
        channels: Mapping[str, Mapping[str, Any]] = DEFAULT_CHANNELS,
        flush_interval_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        *,
        max_bytes: int = DEFAULT_MAX_BYTES,
        max_segments: int | None = None,
        fsync: FsyncMode = FsyncMode.BACKGROUND,
        compress: bool = True,
        metadata: Mapping[str, str] | None = None,
        encoded_channels: Mapping[str, EncodedSchema] | None = None,
    ) -> None:
        if not (math.isfinite(flush_interval_s) and flush_interval_s > 0.0):
            raise RecorderConfigError(f"flush_interval_s must be > 0, got {flush_interval_s!r}")
        if max_bytes < MIN_MAX_BYTES:
            raise RecorderConfigError(f"max_bytes must be >= {MIN_MAX_BYTES}, got {max_bytes}")
        if max_segments is not None and max_segments < 1:
            raise RecorderConfigError(f"max_segments must be >= 1 or None, got {max_segments}")
        self._specs = _channel_specs(channels)
        for topic, enc in (encoded_channels or {}).items():
            if topic in self._specs:
                raise RecorderConfigError(f"{topic}: declared as a JSON and an encoded channel")
            self._specs[topic] = _ChannelSpec(
                topic, enc.name, enc.data, frozenset(), enc.encoding, enc.message_encoding
            )
        self._path = Path(path)
        self._flush_interval_s = float(flush_interval_s)
        self._clock = clock
        self._max_bytes = int(max_bytes)
        self._max_segments = max_segments
        self._compression = CompressionType.ZSTD if compress else CompressionType.NONE
        self._metadata = dict(metadata or {})
        existing = segment_paths(self._path)
        if existing:
            raise LogExistsError(f"flight log {existing[0]} exists; logs are never overwritten")
        try:
            self._path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecorderError(f"cannot create log directory {self._path.parent}: {exc}") from exc

        self._syncer = _Syncer(FsyncMode(fsync))
        self._file: BufferedWriter | None = None
        self._writer: Writer | None = None
        self._ids: dict[str, int] = {}
        self._sequence = dict.fromkeys(self._specs, 0)
        self._live: deque[Path] = deque()
        self._next_index = 0
        self._closed = False
        self._retry_at_s = -math.inf
        self._messages = self._dropped = self._flushes = self._io_errors = 0
        self._opened = self._deleted = 0
        self._last_error: str | None = None
        # Size bookkeeping for the cap: bytes already in the file, bytes waiting in the open
        # chunk, chunks written, and the summary's fixed part (schemas, channels, stats ...).
        self._file_bytes = self._pending_bytes = self._chunks = 0
        self._segment_messages = self._chunk_messages = 0
        self._fixed_bytes = 512 + sum(
            2 * (64 + len(s.schema_name) + len(s.schema_data) + len(s.topic))
            for s in self._specs.values()
        )
        now = self._clock()
        self._last_flush_s = now
        try:
            self._open_segment()
        except OSError as exc:
            self._syncer.stop()
            if isinstance(exc, FileExistsError):
                raise LogExistsError(f"flight log {self._path} exists: {exc}") from exc
            raise RecorderError(f"cannot create flight log {self._path}: {exc}") from exc

    # ------------------------------------------------------------------ public API

    @property
    def paths(self) -> list[Path]:
        """The segments of this log still on disk, oldest first."""
        return list(self._live)

    @property
    def stats(self) -> RecorderStats:
        return RecorderStats(
            messages=self._messages,
            dropped=self._dropped,
            flushes=self._flushes,
            fsyncs=self._syncer.fsyncs,
            io_errors=self._io_errors + self._syncer.errors,
            segments_opened=self._opened,
            segments_deleted=self._deleted,
            last_error=self._last_error or self._syncer.last_error,
        )

    def write(self, channel: str, stamp_s: float, payload: Mapping[str, Any]) -> None:
        """Log ``payload`` on ``channel`` with log time ``stamp_s`` [s, >= 0, Foxglove's
        timeline: pass wall-clock seconds for real dates].

        Raises :class:`UnknownChannelError`, :class:`PayloadError`,
        :class:`RecorderClosedError`; never raises for I/O errors (see :attr:`stats`).
        """
        if self._closed:
            raise RecorderClosedError(f"flight log {self._path} is closed")
        spec = self._specs.get(channel)
        if spec is None:
            raise UnknownChannelError(channel, list(self._specs))
        if spec.message_encoding != "json":
            raise PayloadError(f"{channel} is an encoded channel: use write_encoded")
        stamp_ns = _stamp_ns(stamp_s)
        data = encode_payload(payload)
        if not spec.required.issubset(payload):
            missing = sorted(spec.required.difference(payload))
            raise PayloadError(f"{channel}: payload misses required fields {missing}")
        self._add(channel, stamp_ns, data)

    def write_encoded(self, channel: str, stamp_s: float, data: bytes) -> None:
        """Log already serialised ``data`` on an encoded channel (see ``encoded_channels``).

        Raises like :meth:`write`; never raises for I/O errors.
        """
        if self._closed:
            raise RecorderClosedError(f"flight log {self._path} is closed")
        spec = self._specs.get(channel)
        if spec is None:
            raise UnknownChannelError(channel, list(self._specs))
        if spec.message_encoding == "json":
            raise PayloadError(f"{channel} is a JSON channel: use write")
        self._add(channel, _stamp_ns(stamp_s), bytes(data))

    def _add(self, channel: str, stamp_ns: int, data: bytes) -> None:
        now = self._clock()
        if self._writer is None and not self._recover(now):
            self._dropped += 1
            return
        size = len(data) + _MESSAGE_OVERHEAD
        if self._segment_messages and self._projected_bytes() + size > self._max_bytes:
            self._rotate(now)
        writer = self._writer
        if writer is None:  # the rotation failed; counted, retried later
            self._dropped += 1
            return
        sequence = self._sequence[channel] = (self._sequence[channel] + 1) & 0xFFFFFFFF
        writer.add_message(
            self._ids[channel],
            log_time=stamp_ns,
            data=data,
            publish_time=stamp_ns,
            sequence=sequence,
        )
        self._pending_bytes += size
        self._chunk_messages += 1
        self._segment_messages += 1
        self._messages += 1
        if self._pending_bytes >= CHUNK_BYTES or now - self._last_flush_s >= self._flush_interval_s:
            self._flush(now)

    def flush_if_due(self) -> bool:
        """Flush if ``flush_interval_s`` has passed since the last flush; True if it did.

        Call it from a timer so the crash-loss bound holds while nothing is written.
        """
        now = self._clock()
        if self._closed or now - self._last_flush_s < self._flush_interval_s:
            return False
        self._flush(now)
        return True

    def flush(self) -> None:
        """Write out everything logged so far (and request its fsync)."""
        if not self._closed:
            self._flush(self._clock())

    def close(self) -> None:
        """Finish the segment (summary, footer), wait until it is on disk. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._close_segment()
        self._syncer.stop()

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # ------------------------------------------------------------------ internals

    def _projected_bytes(self) -> int:
        """Upper bound of the segment's size if it were closed now."""
        chunks = self._chunks + (1 if self._chunk_messages else 0)
        per_chunk = _CHUNK_OVERHEAD + _CHUNK_INDEX_PER_CHANNEL * len(self._specs)
        return self._file_bytes + self._pending_bytes + self._fixed_bytes + chunks * per_chunk

    def _open_segment(self) -> None:
        path = segment_path(self._path, self._next_index)
        self._next_index += 1
        file = _open_exclusive(path)
        self._live.append(path)
        self._opened += 1
        try:
            writer = Writer(file, chunk_size=_NO_AUTO_CHUNK, compression=self._compression)
            writer.start(profile="", library=f"cinepilot-recorder {LIBRARY_IDENTIFIER}")
            ids: dict[str, int] = {}
            for spec in self._specs.values():
                schema_id = writer.register_schema(
                    spec.schema_name, spec.schema_encoding, spec.schema_data
                )
                ids[spec.topic] = writer.register_channel(
                    spec.topic, spec.message_encoding, schema_id
                )
            if self._metadata or self._next_index > 1:
                meta = {**self._metadata, "segment": str(self._next_index - 1)}
                writer.add_metadata("cinepilot", meta)
            # The header reaches the disk now, so even an empty crashed segment is MCAP.
            file.flush()
        except OSError:
            with contextlib.suppress(OSError):  # it retries the failed write; one error is enough
                file.close()
            raise
        self._file, self._writer, self._ids = file, writer, ids
        self._file_bytes = file.tell()
        self._pending_bytes = sum(len(s.schema_data) + 64 for s in self._specs.values())
        self._chunks = self._segment_messages = self._chunk_messages = 0
        self._syncer.sync(file.fileno())
        self._syncer.sync_dir(path.parent)
        self._prune()

    def _close_segment(self) -> None:
        writer, file = self._writer, self._file
        self._writer = self._file = None
        if writer is None or file is None:
            return
        try:
            writer.finish()  # writes the last chunk, summary and footer; does not close
            file.flush()
        except OSError as exc:
            self._count_error(exc)
        self._syncer.retire(file)

    def _rotate(self, now: float) -> None:
        self._close_segment()
        self._last_flush_s = now
        try:
            self._open_segment()
        except OSError as exc:
            self._fail(exc, now)

    def _prune(self) -> None:
        if self._max_segments is None:
            return
        while len(self._live) > self._max_segments:
            oldest = self._live.popleft()
            try:
                oldest.unlink()
                self._deleted += 1
            except OSError as exc:
                self._count_error(exc)

    def _flush(self, now: float) -> None:
        self._last_flush_s = now
        self._flushes += 1
        if self._writer is None or self._file is None:
            return
        try:
            self._writer.flush()  # closes the chunk and write(2)s it: now a SIGKILL loses nothing
        except OSError as exc:
            self._fail(exc, now)
            return
        if self._chunk_messages:  # else nothing was written (an empty chunk is skipped)
            self._chunks += 1
            self._pending_bytes = self._chunk_messages = 0
        self._file_bytes = self._file.tell()
        self._syncer.sync(self._file.fileno())

    def _fail(self, exc: OSError, now: float) -> None:
        """Give up the current segment after an I/O error; retry with a new one later."""
        self._count_error(exc)
        file = self._file
        self._writer = self._file = None
        if file is not None:
            # Closed by the syncer: an fdatasync for this fd may still be queued there.
            self._syncer.retire(file)
        self._retry_at_s = now + IO_RETRY_S

    def _recover(self, now: float) -> bool:
        if now < self._retry_at_s:
            return False
        try:
            self._open_segment()
        except OSError as exc:
            self._fail(exc, now)
            return False
        self._last_flush_s = now
        return True

    def _count_error(self, exc: OSError) -> None:
        self._io_errors += 1
        self._last_error = f"{type(exc).__name__}: {exc}"


def _channel_specs(channels: Mapping[str, Mapping[str, Any]]) -> dict[str, _ChannelSpec]:
    if not channels:
        raise RecorderConfigError("at least one channel is needed")
    specs: dict[str, _ChannelSpec] = {}
    for topic, schema in channels.items():
        if not isinstance(topic, str) or not topic:
            raise RecorderConfigError(f"channel names must be non-empty strings, got {topic!r}")
        if not isinstance(schema, Mapping):
            raise RecorderConfigError(f"{topic}: the schema must be a JSON schema object")
        required = schema.get("required", [])
        if not isinstance(required, list) or not all(isinstance(k, str) for k in required):
            raise RecorderConfigError(f"{topic}: 'required' must be a list of field names")
        try:
            data = json.dumps(schema, allow_nan=False, sort_keys=True).encode()
        except (TypeError, ValueError) as exc:
            raise RecorderConfigError(f"{topic}: schema is not JSON: {exc}") from None
        name = schema.get("title", topic)
        specs[topic] = _ChannelSpec(topic, str(name), data, frozenset(required))
    return specs


# --------------------------------------------------------------------------- reading


def read_log(path: Path) -> Iterator[LogMessage]:
    """The JSON messages of one log file in file order: (channel, log time [s], payload).

    A closed file is read through its index; an unfinished one (crash, power cut, still
    being written) is scanned from the start up to its first incomplete or corrupt record.
    Raises :class:`LogFormatError` if the file is not MCAP.
    """
    with open(path, "rb") as file:
        if _has_valid_footer(file):
            yield from _read_indexed(file, path)
        else:
            yield from _scan(file, path)


def read_flight(path: Path) -> Iterator[LogMessage]:
    """The messages of every segment of the log started at ``path``, oldest first."""
    for segment in segment_paths(Path(path)):
        yield from read_log(segment)


def _has_valid_footer(file: IO[bytes]) -> bool:
    """True if the file ends in a footer whose summary CRC checks out.

    Checked by hand because the seeking reader trusts whatever offsets the last bytes hold:
    a file cut at an unlucky place could send it reading gigabytes.
    """
    size = file.seek(0, os.SEEK_END)
    footer_len = 9 + 8 + 8 + 4
    if size < 2 * len(MCAP_MAGIC) + footer_len:
        return False
    file.seek(size - len(MCAP_MAGIC) - footer_len)
    tail = file.read(footer_len + len(MCAP_MAGIC))
    if tail[footer_len:] != MCAP_MAGIC:
        return False
    opcode, length, summary_start, _offsets, crc = struct.unpack("<BQQQI", tail[:footer_len])
    summary_end = size - len(MCAP_MAGIC) - footer_len
    if opcode != Opcode.FOOTER or length != 20 or not 8 < summary_start <= summary_end:
        return False
    if crc == 0:
        return True  # written without CRCs: trust it
    file.seek(summary_start)
    summary = file.read(summary_end - summary_start)
    return zlib.crc32(tail[:25], zlib.crc32(summary)) == crc


def _read_indexed(file: IO[bytes], path: Path) -> Iterator[LogMessage]:
    try:
        file.seek(0)
        reader = make_reader(file)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding != "json":
                continue
            yield LogMessage(channel.topic, message.log_time / 1e9, json.loads(message.data))
    except (McapError, ValueError, struct.error) as exc:
        raise LogFormatError(f"{path}: corrupt closed log: {exc}") from exc


def _scan(file: IO[bytes], path: Path) -> Iterator[LogMessage]:
    file.seek(0)
    magic = file.read(len(MCAP_MAGIC))
    if magic != MCAP_MAGIC and MCAP_MAGIC.startswith(magic.rstrip(b"\0")):
        # Created, then the crash or a full disk came before the magic was out (a power
        # cut may leave that as zeros): a log with nothing in it, not a foreign file.
        return
    if magic != MCAP_MAGIC:
        raise LogFormatError(f"{path} is not an MCAP file")
    topics: dict[int, str] = {}
    # Channels of other encodings (Foxglove protobuf): known, skipped.
    encoded: set[int] = set()
    while True:
        head = file.read(9)
        if len(head) < 9:
            return
        opcode, length = struct.unpack("<BQ", head)
        # Opcode 0 is reserved: zero-filled blocks past the last write after a power cut.
        if opcode == 0 or length > _SCAN_RECORD_LIMIT:
            return
        body = file.read(length)
        if len(body) < length:
            return  # the record the crash interrupted
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            return
        if opcode == Opcode.CHANNEL:
            channel = Channel.read(ReadDataStream(BytesIO(body)))
            topics[channel.id] = channel.topic
            if channel.message_encoding != "json":
                encoded.add(channel.id)
        elif opcode == Opcode.MESSAGE:
            message = Message.read(ReadDataStream(BytesIO(body)), length)
            if message.channel_id in encoded:
                continue
            decoded = _decode(topics, message)
            if decoded is None:
                return
            yield decoded
        elif opcode == Opcode.CHUNK:
            try:
                chunk = Chunk.read(ReadDataStream(BytesIO(body)))
                records = breakup_chunk(chunk, validate_crc=True)
            except (McapError, ValueError, struct.error, RuntimeError, zstandard.ZstdError):
                return  # a chunk that fails its CRC or decompression is torn, not data
            for record in records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                    if record.message_encoding != "json":
                        encoded.add(record.id)
                elif isinstance(record, Message):
                    if record.channel_id in encoded:
                        continue
                    decoded = _decode(topics, record)
                    if decoded is None:
                        return
                    yield decoded


def _decode(topics: Mapping[int, str], message: Message) -> LogMessage | None:
    topic = topics.get(message.channel_id)
    if topic is None:
        return None  # a message before its channel: not a file this recorder wrote intact
    try:
        payload = json.loads(message.data)
    except ValueError:
        return None
    return LogMessage(topic, message.log_time / 1e9, payload)
