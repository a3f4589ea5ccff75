"""Config errors that name the key, the bad value and what is allowed.

Every problem found in a config file becomes a :class:`ConfigIssue` with a key path in
the file's own syntax (``shots.sequences[2].focus.near_offset_m``), the value found and
a message saying what is allowed or how to fix it. :class:`ConfigError` carries all of
them at once, so that one run of ``cinepilot check`` lists everything that is wrong.
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ValidationError

#: Error type of the cross-section checks; its context carries ready-made issues.
SEMANTIC_ERROR_TYPE = "cinepilot_semantic"

_MAX_VALUE_CHARS = 80


@dataclass(frozen=True)
class ConfigIssue:
    """One problem: where (key path), what was found (a short repr), what is allowed."""

    path: str
    value: str
    message: str

    def __str__(self) -> str:
        return f"{self.path or '(top level)'} = {self.value}: {self.message}"


class ConfigError(ValueError):
    """A config that cannot be used; ``issues`` lists every problem found."""

    def __init__(self, issues: Sequence[ConfigIssue], source: str | None = None) -> None:
        self.issues: tuple[ConfigIssue, ...] = tuple(issues)
        self.source = source
        where = f" in {source}" if source else ""
        count = len(self.issues)
        lines = [f"invalid config{where}: {count} issue{'s' if count != 1 else ''}"]
        lines += [f"  {issue}" for issue in self.issues]
        super().__init__("\n".join(lines))


MISSING = "(missing)"


def short_repr(value: Any) -> str:
    """A compact, TOML-like rendering of a found value, cut to a readable length."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = repr(value)
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {short_repr(v)}" for k, v in value.items()) + "}"
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(short_repr(v) for v in value) + "]"
    else:
        text = repr(value)
    if len(text) > _MAX_VALUE_CHARS:
        text = text[: _MAX_VALUE_CHARS - 3] + "..."
    return text


def format_path(parts: Iterable[str | int]) -> str:
    """('shots', 'sequences', 2, 'focus') -> 'shots.sequences[2].focus'."""
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else part
    return out


def _unwrap(annotation: Any) -> list[Any]:
    """The concrete alternatives of an annotation (Optional/Union/Annotated unwrapped)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _unwrap(typing.get_args(annotation)[0])
    if origin is typing.Union or origin is types.UnionType:
        out: list[Any] = []
        for arg in typing.get_args(annotation):
            if arg is not type(None):
                out += _unwrap(arg)
        return out
    return [annotation]


def _is_model(t: Any) -> bool:
    return isinstance(t, type) and issubclass(t, BaseModel)


@dataclass
class _Walk:
    path: list[str | int]
    model: type[BaseModel] | None


def _walk(root: type[BaseModel], loc: Sequence[str | int]) -> _Walk:
    """Follow a pydantic error location through the models.

    Returns the key path as the file writes it (discriminated-union tags, which pydantic
    puts in the location, dropped) and the model that holds the last key, if known.
    """
    path: list[str | int] = []
    candidates: list[Any] = [root]
    holder: type[BaseModel] | None = root
    i = 0
    while i < len(loc):
        part = loc[i]
        models = [c for c in candidates if _is_model(c)]
        if isinstance(part, str) and len(models) > 1:
            # A tagged union: pydantic inserts the tag value before the member's keys.
            tagged = [m for m in models if _tag_of(m) == part]
            if tagged:
                candidates = tagged
                holder = tagged[0]
                i += 1
                continue
        path.append(part)
        next_candidates: list[Any] = []
        holder = None
        for c in candidates:
            if _is_model(c) and isinstance(part, str) and part in c.model_fields:
                holder = c
                next_candidates += _unwrap(c.model_fields[part].annotation)
            elif typing.get_origin(c) in (list, tuple) and isinstance(part, int):
                args = [a for a in typing.get_args(c) if a is not Ellipsis]
                if args:
                    next_candidates += _unwrap(args[min(part, len(args) - 1)])
            elif typing.get_origin(c) is dict and isinstance(part, str):
                next_candidates += _unwrap(typing.get_args(c)[1])
        candidates = next_candidates
        i += 1
    models = [c for c in candidates if _is_model(c)]
    return _Walk(path=path, model=models[0] if len(models) == 1 else holder)


def _tag_of(model: type[BaseModel]) -> str | None:
    field = model.model_fields.get("mode")
    if field is None:
        return None
    args = typing.get_args(field.annotation)
    return args[0] if len(args) == 1 and isinstance(args[0], str) else None


def _description(model: type[BaseModel] | None, key: str | int | None) -> str:
    if model is None or not isinstance(key, str) or key not in model.model_fields:
        return ""
    text = model.model_fields[key].description or ""
    return text.strip().split("\n")[0].rstrip(".")


def _description_along(root: type[BaseModel], loc: Sequence[str | int]) -> str:
    """Description of the innermost field on the location (``nose[0]`` -> ``composition``)."""
    for end in range(len(loc), 0, -1):
        key = loc[end - 1]
        if not isinstance(key, str):
            continue
        holder = _walk(root, loc[: end - 1]).model
        text = _description(holder, key)
        if text:
            return f"{key}: {_lower_first(text)}"
    return ""


def _union_tags(walk: _Walk) -> str:
    """The tags a tagged-union field accepts, from the model that holds it."""
    if walk.model is None or not walk.path or not isinstance(walk.path[-1], str):
        return "the documented modes"
    field = walk.model.model_fields.get(walk.path[-1])
    if field is None:
        return "the documented modes"
    tags = [t for m in _unwrap(field.annotation) if _is_model(m) and (t := _tag_of(m))]
    return ", ".join(repr(t) for t in tags) or "the documented modes"


def _message(error: Any, walk: _Walk, root: type[BaseModel]) -> str:
    kind = error["type"]
    msg = str(error["msg"])
    last = walk.path[-1] if walk.path else None
    if kind == "extra_forbidden":
        parent = _walk(root, error["loc"][:-1]).model
        allowed = list(parent.model_fields) if parent is not None else []
        close = difflib.get_close_matches(str(last), allowed, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        return f"unknown key; {hint}allowed here: {', '.join(allowed)}"
    if kind == "missing":
        desc = _lower_first(_description(walk.model, last) or "see the docs")
        return f"required key missing: add {last} ({desc})"
    if kind == "union_tag_not_found":
        return f"required key missing: add mode, one of {_union_tags(walk)}"
    if kind == "union_tag_invalid":
        return f"mode {error['ctx']['tag']!r} is not one of {error['ctx']['expected_tags']}"
    if kind == "value_error":
        msg = msg.removeprefix("Value error, ")
    elif kind == "finite_number":
        msg = "must be a finite number (no nan or inf here)"
    desc = _description_along(root, error["loc"])
    text = _lower_first(msg)
    if desc:
        text += f" ({desc})"
    return text


def _lower_first(text: str) -> str:
    """Lower-case a sentence's first letter, unless it starts an acronym (MAVLink, NED)."""
    if not text or (len(text) > 1 and text[1].isupper()):
        return text
    return text[0].lower() + text[1:]


def issues_from_validation_error(
    error: ValidationError, root: type[BaseModel], prefix: Sequence[str | int] = ()
) -> list[ConfigIssue]:
    """Translate pydantic's errors into issues with file key paths and helpful messages."""
    issues: list[ConfigIssue] = []
    for e in error.errors(include_url=False):
        if e["type"] == SEMANTIC_ERROR_TYPE:
            for issue in e["ctx"]["issues"]:
                path = format_path([*prefix]) + ("." if prefix and issue.path else "")
                issues.append(ConfigIssue(path + issue.path, issue.value, issue.message))
            continue
        walk = _walk(root, tuple(e["loc"]))
        value = MISSING if e["type"] == "missing" else short_repr(e.get("input"))
        parts = [*prefix, *walk.path]
        if e["type"] == "union_tag_invalid":
            # Point at the tag itself rather than at the whole table.
            parts.append("mode")
            value = short_repr(e["ctx"]["tag"])
        elif e["type"] == "union_tag_not_found":
            parts.append("mode")
            value = MISSING
        issues.append(ConfigIssue(format_path(parts), value, _message(e, walk, root)))
    return issues
