"""Constrained scalar types and helpers shared by the config sections.

Scalars are strict: TOML already types its values, so a string where a number belongs,
or ``"yes"`` where a boolean belongs, is a mistake to report rather than to coerce.
Integers are accepted where a float is expected (``dt_s = 1`` means 1.0 s).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

from pydantic import AfterValidator, ConfigDict, Field, ValidationInfo
from pydantic import BaseModel as _PydanticBaseModel

from cinepilot.shots.script import MAX_WEIGHT

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


class Section(_PydanticBaseModel):
    """Base of every config table: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        allow_inf_nan=False,
        validate_default=True,
        use_attribute_docstrings=True,
    )


def _not_nan(value: float) -> float:
    if math.isnan(value):
        raise ValueError("must be a number or inf, not nan")
    return value


Real = Annotated[float, Field(strict=True)]
PositiveReal = Annotated[float, Field(strict=True, gt=0.0)]
NonNegativeReal = Annotated[float, Field(strict=True, ge=0.0)]
#: A float that may be ``inf`` (TOML writes it ``inf``), never nan.
RealOrInf = Annotated[float, Field(strict=True, allow_inf_nan=True), AfterValidator(_not_nan)]
Weight = Annotated[float, Field(strict=True, ge=0.0, le=MAX_WEIGHT)]
Normalised = Annotated[float, Field(strict=True, ge=0.0, le=1.0)]
#: Names that appear in Zenoh keys and in shot scripts: letters, digits, '_' and '-'.
Identifier = Annotated[str, Field(strict=True, pattern=r"^[A-Za-z0-9_-]{1,64}$")]


def resolve_file(value: Path | None, info: ValidationInfo, what: str) -> Path | None:
    """Resolve a path against the config file's folder and, when asked, require it exists."""
    if value is None:
        return None
    context = info.context or {}
    base = context.get("base_dir")
    path = value.expanduser()
    if not path.is_absolute() and base is not None:
        path = Path(base) / path
    if context.get("check_files", False) and not path.is_file():
        raise ValueError(f"{what} {str(path)!r} does not exist or is not a file")
    return path


_Built = TypeVar("_Built", bound="DataclassInstance")


def build(target: type[_Built], section: Section, **overrides: Any) -> _Built:
    """The dataclass ``target`` from ``section``'s fields of the same name, then ``overrides``.

    A table names a setting as the code does, so a setting is copied by name once here
    rather than listed by hand in every builder, where one could be forgotten.
    """
    names = {f.name for f in dataclasses.fields(target)}
    values = {name: getattr(section, name) for name in type(section).model_fields if name in names}
    return target(**(values | overrides))
