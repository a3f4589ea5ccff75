"""Shot scripts on the wire: the ``shot`` message and the daemon's ``shot/verdict`` answer.

Schema ``cinepilot/shot/1``
===========================

Key ``<prefix>/shot``, put by a ground tool (the console, ``cinepilot shot push``); a UTF-8
JSON object of at most 256 KiB with exactly two fields:

- ``schema``: exactly ``"cinepilot/shot/1"``.
- ``shots``: the config file's ``[shots]`` table as a JSON object, in the same units and
  with the same checks as the file (:mod:`cinepilot.config.shots_model`; durations [s],
  angles [rad], weights as in Table I of the paper). This module checks the envelope
  only; the table is validated by ``CinepilotConfig.replace_shots``, the code that
  ``cinepilot check`` runs, so a file and a message are held to one standard.

A worked example: one 20 s sequence framing the target ``man`` as the ``cowboy`` preset
does, from 6 m::

    {"schema": "cinepilot/shot/1",
     "shots": {"name": "walk", "sequences": [
        {"name": "follow", "duration_s": 20.0,
         "targets": {"man": {"presets": ["cowboy"], "distance_m": 6.0}}}]}}

Schema ``cinepilot/shot_verdict/1``
===================================

Key ``<prefix>/shot/verdict``, published by the daemon once for every shot message::

    {"schema": "cinepilot/shot_verdict/1", "stamp_s": 12.3,
     "payload_sha256": "<hex digest of the shot message's bytes>",
     "accepted": false, "shot": null,
     "issues": [{"path": "shots.sequences[0].duration_s", "value": "-1.0",
                 "message": "Input should be greater than 0"}]}

- ``stamp_s``: the daemon's clock when it answered [s].
- ``payload_sha256``: names the message answered (a sender hashes what it put and waits
  for that digest: shot/1 needs no request id).
- ``accepted``: true when ``issues`` is empty; ``shot`` is then the new script's name,
  otherwise null.
- ``issues``: (path, value found, what is allowed), those of ``cinepilot check``.

An envelope that is not right raises :class:`~cinepilot.messages.errors.MessageError`
(``malformed``, ``not_object``, ``schema``, ``unknown_field``, ``missing_field``, ``type``);
its ``detail`` is the text a verdict's issue carries.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

from cinepilot.messages import strict_json
from cinepilot.messages.errors import MessageError, Reason

SHOT_SCHEMA = "cinepilot/shot/1"
SHOT_VERDICT_SCHEMA = "cinepilot/shot_verdict/1"
#: A shot script is a small document; anything larger is refused before decoding.
MAX_SHOT_BYTES = 256 * 1024


def parse_shot_message(payload: bytes) -> Mapping[str, Any]:
    """The ``shots`` table of a ``cinepilot/shot/1`` message (validated by the config).

    Decoded with the same strict decoder as every input: bounded size and nesting, no
    NaN/Infinity literals, no duplicate keys. Raises :class:`MessageError` only.
    """
    try:
        body = strict_json.decode(payload, MAX_SHOT_BYTES)
    except MessageError as exc:
        raise MessageError(exc.reason, f"shot message: {exc.detail}") from None
    if not isinstance(body, dict) or body.get("schema") != SHOT_SCHEMA:
        raise MessageError(
            Reason.NOT_OBJECT if not isinstance(body, dict) else Reason.SCHEMA,
            f"shot message must be an object with schema {SHOT_SCHEMA!r}",
        )
    extra = set(body) - {"schema", "shots"}
    if extra:
        raise MessageError(Reason.UNKNOWN_FIELD, f"shot message: unknown fields {sorted(extra)}")
    shots = body.get("shots")
    if not isinstance(shots, dict):
        raise MessageError(
            Reason.MISSING_FIELD if shots is None else Reason.TYPE,
            "shot message: 'shots' must be an object (the [shots] table)",
        )
    return shots


def encode_shot_message(shots: Mapping[str, Any]) -> bytes:
    """The ``cinepilot/shot/1`` payload carrying a ``[shots]`` table."""
    return json.dumps({"schema": SHOT_SCHEMA, "shots": dict(shots)}, allow_nan=False).encode()


def shot_verdict_body(
    payload: bytes,
    stamp_s: float,
    shot_name: str | None,
    issues: Sequence[tuple[str, str, str]] = (),
) -> dict[str, Any]:
    """The daemon's verdict (schema ``cinepilot/shot_verdict/1``) on the shot message
    ``payload``: accepted as ``shot_name`` when ``issues`` is empty."""
    return {
        "schema": SHOT_VERDICT_SCHEMA,
        "stamp_s": stamp_s,
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
        "accepted": not issues,
        "shot": shot_name if not issues else None,
        "issues": [{"path": p, "value": v, "message": m} for p, v, m in issues],
    }
