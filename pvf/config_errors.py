"""Configuration errors in one line each: the field, what is wrong, the value, the range.

For the CLI's config files and the compose file alike: pydantic's own message names the
field and one bound ("Input should be less than or equal to 20"); an operator fixing a
file also needs the value given and the whole valid range, e.g.
``mass_kg: Input should be less than or equal to 20 (got 50; valid: (0.05, 20])``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import annotated_types as at
from pydantic import BaseModel, ValidationError

Loc = tuple[str | int, ...]


def describe(
    exc: ValidationError, model: type[BaseModel] | None = None, inner_loc: Sequence[Loc] = ()
) -> str:
    """Every error of ``exc`` as ``field.path: message (got value; valid: range)``, joined
    by ``; ``. ``model``: the model validated, for the ranges of its numeric fields;
    ``inner_loc``: per error, a location inside the field the validator reported (one
    entry per error, or none)."""
    parts = []
    for i, e in enumerate(exc.errors()):
        path = (*e["loc"], *(inner_loc[i] if i < len(inner_loc) else ()))
        loc = ".".join(str(p) for p in path) or "<root>"
        msg = e["msg"].removeprefix("Value error, ")
        got = e.get("input")
        notes = []
        if isinstance(got, str | int | float) and e["type"] != "missing":
            notes.append(f"got {got!r}")
        valid = None if model is None else valid_range(model, path)
        if valid:
            notes.append(f"valid: {valid}")
        parts.append(f"{loc}: {msg}" + (f" ({'; '.join(notes)})" if notes else ""))
    return "; ".join(parts)


def valid_range(model: type[BaseModel], path: Loc) -> str | None:
    """The interval a numeric field at ``path`` of ``model`` accepts, e.g. ``(0.05, 20]``;
    None if the path is no such field or it has no bounds."""
    field = None
    for part in path:
        if not (isinstance(part, str) and isinstance(model, type) and part in model.model_fields):
            return None
        field = model.model_fields[part]
        annotation = field.annotation
        model = annotation if isinstance(annotation, type) else None  # type: ignore[assignment]
    if field is None:
        return None
    lo: Any = None
    hi: Any = None
    lo_open = hi_open = True
    for m in field.metadata:
        if isinstance(m, at.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, at.Ge):
            lo, lo_open = m.ge, False
        elif isinstance(m, at.Lt):
            hi, hi_open = m.lt, True
        elif isinstance(m, at.Le):
            hi, hi_open = m.le, False
    if lo is None and hi is None:
        return None
    left = "(-inf" if lo is None else f"{'(' if lo_open else '['}{lo:g}"
    right = "inf)" if hi is None else f"{hi:g}{')' if hi_open else ']'}"
    return f"{left}, {right}"
