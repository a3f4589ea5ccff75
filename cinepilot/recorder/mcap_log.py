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
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from io import BufferedWriter
from pathlib import Path
from typing import Any

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from cinepilot.recorder.channels import DEFAULT_CHANNELS
from cinepilot.recorder.encoding import encode_payload, stamp_to_ns
from cinepilot.recorder.errors import (
    LogExistsError,
    PayloadError,
    RecorderClosedError,
    RecorderConfigError,
    RecorderError,
    UnknownChannelError,
)
from cinepilot.recorder.segments import (
    FsyncMode,
    Syncer,
    open_exclusive,
    segment_path,
    segment_paths,
)

DEFAULT_MAX_BYTES = 128 * 1024 * 1024
MIN_MAX_BYTES = 64 * 1024
# A chunk is also closed when it holds this much, so one flush never writes megabytes and
# a burst (a long plan every tick) cannot make the crash-loss window exceed the interval.
CHUNK_BYTES = 256 * 1024
# After an I/O error, try a fresh segment this much later [s]: a full disk rarely heals
# at once, and retrying on every write would cost a failed open() per message.
IO_RETRY_S = 5.0
# Bytes a message adds beyond its payload: the Message record (opcode, length, channel id,
# sequence, two times) inside the chunk, and its MessageIndex entry (time, offset).
_MESSAGE_OVERHEAD = 9 + 2 + 4 + 8 + 8 + 16
# A chunk's own record header plus its ChunkIndex in the summary, for up to all channels.
_CHUNK_OVERHEAD = 64
_CHUNK_INDEX_PER_CHANNEL = 10 + 15  # offset-map entry + MessageIndex record header
_NO_AUTO_CHUNK = 1 << 62  # the recorder closes chunks itself, so it knows their count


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

        self._syncer = Syncer(FsyncMode(fsync))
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
        stamp_ns = stamp_to_ns(stamp_s)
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
        self._add(channel, stamp_to_ns(stamp_s), bytes(data))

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
        file = open_exclusive(path)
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
