"""Reading a flight log back: closed files through their index, unfinished ones by a scan.

A file the recorder did not close (SIGKILL, power cut, still being written) has no
summary; it is read record by record from the start and the first incomplete, zero-filled
or CRC-failing record ends it (see :mod:`cinepilot.recorder.mcap_log` for why that prefix
is valid). The closed index is trusted only after its CRC is checked by hand.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator, Mapping
from io import BytesIO
from pathlib import Path
from typing import IO, Any, NamedTuple

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk

from cinepilot.recorder.errors import LogFormatError
from cinepilot.recorder.segments import segment_paths

MCAP_MAGIC = b"\x89MCAP0\r\n"
# Records longer than this in an unfinished file are garbage (a torn length field): our
# chunks are ~CHUNK_BYTES, so nothing legitimate comes near it.
_SCAN_RECORD_LIMIT = 64 * 1024 * 1024


class LogMessage(NamedTuple):
    """One logged message: topic, log time [s] and the decoded JSON payload."""

    channel: str
    stamp_s: float
    payload: dict[str, Any]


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
    for record in _records(file):
        if isinstance(record, Channel):
            topics[record.id] = record.topic
            if record.message_encoding != "json":
                encoded.add(record.id)
        elif record.channel_id not in encoded:
            decoded = _decode(topics, record)
            if decoded is None:
                return
            yield decoded


def _records(file: IO[bytes]) -> Iterator[Channel | Message]:
    """The channels and messages after the magic, top-level or inside chunks, up to the
    first record that is incomplete, zero-filled, a data end or a torn chunk."""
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
            yield Channel.read(ReadDataStream(BytesIO(body)))
        elif opcode == Opcode.MESSAGE:
            yield Message.read(ReadDataStream(BytesIO(body)), length)
        elif opcode == Opcode.CHUNK:
            try:
                chunk = Chunk.read(ReadDataStream(BytesIO(body)))
                records = breakup_chunk(chunk, validate_crc=True)
            except (McapError, ValueError, struct.error, RuntimeError, zstandard.ZstdError):
                return  # a chunk that fails its CRC or decompression is torn, not data
            yield from (r for r in records if isinstance(r, Channel | Message))


def _decode(topics: Mapping[int, str], message: Message) -> LogMessage | None:
    topic = topics.get(message.channel_id)
    if topic is None:
        return None  # a message before its channel: not a file this recorder wrote intact
    try:
        payload = json.loads(message.data)
    except ValueError:
        return None
    return LogMessage(topic, message.log_time / 1e9, payload)
