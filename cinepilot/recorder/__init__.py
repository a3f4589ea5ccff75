"""The flight log: a crash-safe MCAP recorder with JSON-schema channels Foxglove opens."""

from cinepilot.recorder.channels import DEFAULT_CHANNELS
from cinepilot.recorder.mcap_log import (
    FlightRecorder,
    FsyncMode,
    LogExistsError,
    LogFormatError,
    LogMessage,
    PayloadError,
    RecorderClosedError,
    RecorderConfigError,
    RecorderError,
    RecorderStats,
    UnknownChannelError,
    encode_payload,
    read_flight,
    read_log,
    segment_path,
    segment_paths,
)

__all__ = [
    "DEFAULT_CHANNELS",
    "FlightRecorder",
    "FsyncMode",
    "LogExistsError",
    "LogFormatError",
    "LogMessage",
    "PayloadError",
    "RecorderClosedError",
    "RecorderConfigError",
    "RecorderError",
    "RecorderStats",
    "UnknownChannelError",
    "encode_payload",
    "read_flight",
    "read_log",
    "segment_path",
    "segment_paths",
]
