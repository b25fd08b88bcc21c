"""An identified model of a built-in arm: its own link inertias and joint friction, and
nothing else of its own.

Identification changes the dynamics only. Everything else (the joints and their console
names, DH, limits, ftmax, the tool frame, the jaw) is the arm's as every service reads it
from the built-in description: the slave computes the MTM's pose with the built-in
kinematics, so a file with other kinematics put the fixture 20 mm off, and permuted
console names let the master read a misordered sample (review findings).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Final

from hal.models.description import ArmDescription, DescriptionError, load_arm

IDENTIFIED_FIELDS: Final = frozenset({"link", "damping", "coulomb_friction", "armature"})
# Numbers written otherwise (π/2 for 1.5708, a degree round trip) are the same numbers.
SAME_NUMBER_ABS_TOL: Final = 1e-5


def load_identified(path: Path, builtin: str) -> ArmDescription:
    """The description at ``path``, checked to be the built-in arm ``builtin`` ("mtm",
    "psm") but for :data:`IDENTIFIED_FIELDS` (numbers to within 1e-5); raises
    DescriptionError naming the first field that differs."""
    reference = load_arm(builtin)
    desc = load_arm(path)
    if desc.joint_names != reference.joint_names:
        raise DescriptionError(
            f"{path} has joints {list(desc.joint_names)}; a model of the {builtin} needs "
            f"{list(reference.joint_names)}"
        )
    skip: Any = {"parameters_source": True, "joints": {"__all__": IDENTIFIED_FIELDS}}
    where = _first_difference(desc.model_dump(exclude=skip), reference.model_dump(exclude=skip))
    if where is not None:
        raise DescriptionError(
            f"{path}: {where} differs from the {builtin}'s; a model may change only the "
            f"joints' {sorted(IDENTIFIED_FIELDS)}"
        )
    return desc


def _first_difference(a: object, b: object, path: str = "") -> str | None:
    """Where ``a`` and ``b`` (dumped models) differ, numbers beyond the tolerance; None."""
    if isinstance(a, dict) and isinstance(b, dict):
        keys = sorted(a.keys() | b.keys())
        found = (_first_difference(a.get(k), b.get(k), f"{path}.{k}".lstrip(".")) for k in keys)
        return next((w for w in found if w is not None), None)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            return path
        pairs = enumerate(zip(a, b, strict=True))
        found = (_first_difference(x, y, f"{path}[{i}]") for i, (x, y) in pairs)
        return next((w for w in found if w is not None), None)
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        return None if math.isclose(a, b, rel_tol=0.0, abs_tol=SAME_NUMBER_ABS_TOL) else path
    return None if a == b else path
