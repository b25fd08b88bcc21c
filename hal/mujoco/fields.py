"""Shared pydantic building blocks of the scenario models: frozen base, bounded floats."""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, Strict


class Frozen(BaseModel):
    """Immutable, and unknown keys are errors (a typo in a scenario file is reported)."""

    model_config = ConfigDict(frozen=True, extra="forbid")


# Strict: a YAML string "3" or a bool is refused, an int is accepted as a float.
Real = Annotated[float, Strict(), Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Strict(), Field(ge=0.0, allow_inf_nan=False)]
Angle = Annotated[float, Strict(), Field(ge=-math.pi, le=math.pi, allow_inf_nan=False)]
RoomCoordinate = Annotated[float, Strict(), Field(ge=-5.0, le=5.0, allow_inf_nan=False)]
HandCoordinate = Annotated[float, Strict(), Field(ge=-1.0, le=1.0, allow_inf_nan=False)]
SlabLength = Annotated[float, Strict(), Field(ge=0.005, le=1.0, allow_inf_nan=False)]
Amplitude5cm = Annotated[float, Strict(), Field(ge=-0.05, le=0.05, allow_inf_nan=False)]
Offset20cm = Annotated[float, Strict(), Field(ge=-0.2, le=0.2, allow_inf_nan=False)]
Force20N = Annotated[float, Strict(), Field(ge=-20.0, le=20.0, allow_inf_nan=False)]
Gain = Annotated[float, Strict(), Field(ge=0.0, le=1e6, allow_inf_nan=False)]
Time = Annotated[float, Strict(), Field(ge=0.0, le=3600.0, allow_inf_nan=False)]
