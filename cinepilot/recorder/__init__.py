"""The flight log: a crash-safe MCAP recorder with JSON-schema channels Foxglove opens.

- :mod:`~cinepilot.recorder.channels`: the channels and their JSON schemas;
- :mod:`~cinepilot.recorder.mcap_log`: the recorder (chunks, flushes, rotation);
- :mod:`~cinepilot.recorder.encoding`: payloads and stamps as they go into the file;
- :mod:`~cinepilot.recorder.segments`: the files on disk and their fsync policy;
- :mod:`~cinepilot.recorder.reader`: reading a log back, closed or cut short;
- :mod:`~cinepilot.recorder.foxglove`: Foxglove's protobuf schemas for the 3D panel.
"""

from cinepilot.recorder.channels import DEFAULT_CHANNELS
from cinepilot.recorder.encoding import encode_payload
from cinepilot.recorder.errors import (
    LogExistsError,
    LogFormatError,
    PayloadError,
    RecorderClosedError,
    RecorderConfigError,
    RecorderError,
    UnknownChannelError,
)
from cinepilot.recorder.mcap_log import FlightRecorder, RecorderStats
from cinepilot.recorder.reader import LogMessage, read_flight, read_log
from cinepilot.recorder.segments import FsyncMode, segment_path, segment_paths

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
