"""``cinepilot/target/1`` messages as raw JSON objects, for tests that feed the parser."""

from __future__ import annotations

from typing import Any

from cinepilot.messages.targets import SCHEMA_ID


def track_object(
    target_id: str, stamp_s: float, frame: str, position: Any, **fields: Any
) -> dict[str, Any]:
    """The fields every track carries (schema, id, stamp, frame, position), then ``fields``
    in their order; nothing is checked, so a test can build a wrong message too."""
    return {
        "schema": SCHEMA_ID,
        "id": target_id,
        "stamp_s": stamp_s,
        "frame": frame,
        "position": position,
        **fields,
    }
