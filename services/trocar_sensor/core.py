"""Tool–tissue force processing: tare, low-pass filter, contact detection (SPEC §3.6).

Pure: raw force samples and their times in, filtered force and contact state out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

Vec3 = NDArray[np.float64]


class TrocarConfig(BaseModel):
    """Filter and detector parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cutoff_hz: float = Field(30.0, gt=0.0, le=500.0, description="first-order low-pass [Hz]")
    contact_on_n: float = Field(0.5, gt=0.0, le=20.0, description="δ: contact above [N]")
    contact_off_n: float = Field(0.35, ge=0.0, le=20.0, description="contact ends below [N]")
    debounce_s: float = Field(0.01, ge=0.0, le=1.0, description="state must hold this long [s]")
    tare_samples: int = Field(200, ge=1, le=100000, description="samples averaged by a tare")
    max_force_n: float = Field(50.0, gt=0.0, le=1000.0, description="reject beyond [N]")

    @model_validator(mode="after")
    def _hysteresis(self) -> TrocarConfig:
        if not self.contact_off_n < self.contact_on_n:
            raise ValueError(
                f"contact_off_n ({self.contact_off_n}) must be below contact_on_n "
                f"({self.contact_on_n})"
            )
        return self


@dataclass(frozen=True)
class TrocarOutput:
    """One processed sample.

    Attributes:
        t_s: Sample time in [s].
        force_n: Filtered, tared force (3,) of the tissue on the tool, slave frame, in [N].
        norm_n: ‖force_n‖ in [N].
        contact: Debounced contact state.
        taring: True while a tare is collecting samples (contact is forced off).
    """

    t_s: float
    force_n: Vec3
    norm_n: float
    contact: bool
    taring: bool


@dataclass
class TrocarCore:
    """Tare, filter, detect. Call :meth:`tare` at start and on command."""

    config: TrocarConfig = field(default_factory=TrocarConfig)
    rejected: int = 0
    _bias: Vec3 = field(default_factory=lambda: np.zeros(3), init=False, repr=False)
    _filtered: Vec3 | None = field(default=None, init=False, repr=False)
    _t_prev: float | None = field(default=None, init=False, repr=False)
    _contact: bool = field(default=False, init=False, repr=False)
    _since: float = field(default=-math.inf, init=False, repr=False)
    _tare_buf: list[Vec3] | None = field(default=None, init=False, repr=False)

    @property
    def in_contact(self) -> bool:
        """Whether contact is detected now (after hysteresis and debouncing)."""
        return self._contact

    @property
    def taring(self) -> bool:
        """Whether a tare is collecting samples now."""
        return self._tare_buf is not None

    @property
    def bias_n(self) -> Vec3:
        """The current bias (3,) subtracted from raw samples, in [N]."""
        return self._bias.copy()

    def tare(self) -> bool:
        """Start collecting ``tare_samples`` raw samples, whose mean becomes the bias;
        return whether it started.

        Refused while the tool is in contact: the bias would absorb the tissue force, so
        contact would be missed while pressing and a false contact (with interaction
        points recorded from it) would appear on lift-off.
        """
        if self.in_contact:
            return False
        self._tare_buf = []
        return True

    def update(self, t_s: float, raw_force_n: Vec3) -> TrocarOutput | None:
        """Process one raw sample; returns ``None`` (and counts it) if it is rejected."""
        raw = np.asarray(raw_force_n, dtype=np.float64)
        if (
            raw.shape != (3,)
            # A non-finite sum: NaN or inf, or else values so large that the force limit
            # below rejects them anyway (cheaper than np.isfinite on three values).
            or not math.isfinite(sum(raw.tolist()))
            or not math.isfinite(t_s)
            or _norm(raw) > self.config.max_force_n
            or (self._t_prev is not None and t_s <= self._t_prev)
        ):
            self.rejected += 1
            return None
        if self._tare_buf is not None:
            self._tare_buf.append(raw)
            if len(self._tare_buf) >= self.config.tare_samples:
                self._bias = np.mean(self._tare_buf, axis=0)
                self._tare_buf = None
                self._filtered = None
            self._t_prev = t_s
            self._contact = False
            return TrocarOutput(t_s, np.zeros(3), 0.0, False, True)
        f = raw - self._bias
        if self._filtered is None or self._t_prev is None:
            self._filtered = f
        else:
            # Exact discretisation of a first-order low-pass for an irregular period.
            a = 1.0 - math.exp(-2.0 * math.pi * self.config.cutoff_hz * (t_s - self._t_prev))
            self._filtered = self._filtered + a * (f - self._filtered)
        self._t_prev = t_s
        norm = _norm(self._filtered)
        self._detect(t_s, norm)
        return TrocarOutput(t_s, self._filtered.copy(), norm, self._contact, False)

    def _detect(self, t_s: float, norm_n: float) -> None:
        c = self.config
        wants = norm_n > c.contact_on_n if not self._contact else norm_n >= c.contact_off_n
        if wants == self._contact:
            self._since = -math.inf
            return
        if self._since == -math.inf:
            self._since = t_s
        if t_s - self._since >= c.debounce_s:
            self._contact = wants
            self._since = -math.inf


def _norm(v: Vec3) -> float:
    """‖v‖ computed as ``np.linalg.norm`` does (√(v·v)), minus its overhead (1 kHz)."""
    return math.sqrt(v.dot(v))
