"""Tool–tissue force processing: tare, low-pass filter, contact detection (SPEC §3.6).

Pure: raw force samples and their times in, filtered force and contact state out.

A tare must never learn a tissue force as the sensor's bias: contact would then be
missed while the tool presses, and a false contact (recording interaction points in free
air) would appear on lift-off. So a tare is refused while contact is detected, pending
or near (the filtered force at the release threshold), and one whose samples did not stay
steady within ``tare_tolerance_n`` (a touch during the tare window) is aborted: a
commanded tare keeps the old bias, the start-up tare, which has none, tries again.

The sample clock may step (a robot's clock corrected, a simulator reset): a gap longer
than ``restart_gap_s`` either way restarts the filter and the detector instead of
rejecting every later sample as out of order. One sample stamped ahead by more than
``max_sample_gap_s`` (and at most ``restart_gap_s``) is recognised when the next comes
back before it, within ``max_sample_gap_s`` of the one before (a smaller lead costs the
samples within it): it is counted in ``future_stamps``, and the clock, the filter, the
detector and a tare's window go on as they were before it. So a second publisher in the
same frame whose clock runs ahead of the sensor's, at up to the sensor's own rate, costs
its own samples only, each counted (a faster one puts outliers in a row: see below).
Not recognised: an outlier followed by a gap longer than ``max_sample_gap_s``, or by
another outlier further ahead; samples are then rejected until the clock catches up with
it, as they all were before. A real forward step of the clock is followed (no
later sample comes back before it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from services.trocar_sensor.config import TARE_BLOCKS, TrocarConfig

Vec3 = NDArray[np.float64]


class TrocarOutput(NamedTuple):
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


class _Detector(NamedTuple):
    """The filter's and detector's state, kept across a sample that may be an outlier."""

    filtered: Vec3 | None
    since: float
    contact: bool
    norm: float
    raw_norm: float


@dataclass
class TrocarCore:
    """Tare, filter, detect. Call :meth:`tare` at start and on command."""

    config: TrocarConfig = field(default_factory=TrocarConfig)
    rejected: int = 0
    last_error: str = ""  # why the last rejected sample was rejected
    tares_taken: int = 0
    tares_refused: int = 0  # asked for while in (or near) contact
    tares_aborted: int = 0  # the window was not steady (the tool touched something)
    clock_restarts: int = 0  # jumps of the sample clock beyond restart_gap_s
    future_stamps: int = 0  # samples stamped ahead, seen as such when the next came back
    wrong_frame: int = 0  # samples in a frame other than config.frame_id (rejected)
    _bias: Vec3 = field(default_factory=lambda: np.zeros(3), init=False, repr=False)
    _filtered: Vec3 | None = field(default=None, init=False, repr=False)
    _t_prev: float | None = field(default=None, init=False, repr=False)
    # The stamp before _t_prev, while the sample at _t_prev jumped ahead of it by more
    # than max_sample_gap_s (within restart_gap_s): the next sample may show it an outlier.
    _t_before_jump: float | None = field(default=None, init=False, repr=False)
    # The filter and detector as they were before that sample (None while taring).
    _jump_snapshot: _Detector | None = field(default=None, init=False, repr=False)
    # While taring: the window that sample went into, and its length then.
    _jump_tare: tuple[list[Vec3], int] | None = field(default=None, init=False, repr=False)
    _contact: bool = field(default=False, init=False, repr=False)
    _since: float = field(default=-math.inf, init=False, repr=False)
    _tare_buf: list[Vec3] | None = field(default=None, init=False, repr=False)
    _norm: float = field(default=0.0, init=False, repr=False)  # last filtered ‖f‖ [N]
    _raw_norm: float = field(default=0.0, init=False, repr=False)  # last tared raw ‖f‖ [N]

    @property
    def in_contact(self) -> bool:
        """Whether contact is detected now (after hysteresis and debouncing)."""
        return self._contact and not self.untared

    @property
    def untared(self) -> bool:
        """No bias is known: a restarted service before its first tare. Its contact says
        nothing (the raw force may be the sensor's bias, or a tissue force a tare at start
        would have learnt as one: review finding, a restart pressing 2 N into tissue then
        reported contact in free air), so none is reported, and a commanded tare is not
        refused by it."""
        return self.config.restarted and self.tares_taken == 0

    @property
    def taring(self) -> bool:
        """Whether a tare is collecting samples now."""
        return self._tare_buf is not None

    @property
    def bias_n(self) -> Vec3:
        """The current bias (3,) subtracted from raw samples, in [N]."""
        return self._bias.copy()

    def tare(self) -> bool:
        """Start collecting ``tare_samples`` raw samples, whose mean becomes the bias if
        they stay steady; return whether it started (a tare in progress starts again).

        Refused (and counted) while contact is detected or pending, or the filtered or
        the last raw (tared) force is at the release threshold: the bias would absorb the
        tissue force (the filter lags a touch that has just begun).
        """
        now = _Detector(self._filtered, self._since, self._contact, self._norm, self._raw_norm)
        # The last sample may be an outlier stamped ahead: the state before it counts too.
        judged = (now, self._jump_snapshot) if not self.untared else ()
        if any(self._refuses_tare(d) for d in judged if d is not None):
            self.tares_refused += 1
            return False
        self._tare_buf = []
        self._jump_snapshot = self._jump_tare = None  # a discount must not undo the tare
        self._since = -math.inf
        return True

    def _refuses_tare(self, d: _Detector) -> bool:
        """Whether the detector state ``d`` is in contact, pending, or near release."""
        near = max(d.norm, d.raw_norm) >= self.config.contact_off_n
        return d.contact or d.since != -math.inf or near

    def update(
        self, t_s: float, raw_force_n: Vec3, frame_id: str | None = None
    ) -> TrocarOutput | None:
        """Process one raw sample, measured in ``frame_id`` (None: not known, not checked);
        returns ``None`` (and counts it) if it is rejected."""
        expected = self.config.frame_id
        if frame_id is not None and expected is not None and frame_id != expected:
            # Another frame's force would steer the engine's normal estimate and contact
            # direction wrongly: rejected like an implausible sample (the state is held).
            self.wrong_frame += 1
            self.reject(f"wrench in frame {frame_id[:64]!r}; expected {expected!r}")
            return None
        raw = np.asarray(raw_force_n, dtype=np.float64)
        back = self._back_after_outlier(t_s)  # the last sample was then an outlier
        why = self._rejection(t_s, raw, back)
        if why:
            self.reject(why)
            return None
        if back:
            self._discount_jump()
        prev = self._t_prev
        if prev is not None and abs(t_s - prev) > self.config.restart_gap_s:
            self._restart()
            prev = None
        self._note_jump(t_s, prev)
        if self._tare_buf is not None:
            self._tare_buf.append(raw)
            if self._t_before_jump is not None:  # it may be an outlier: it may leave again
                self._jump_tare = (self._tare_buf, len(self._tare_buf))
            if len(self._tare_buf) >= self.config.tare_samples:
                self._finish_tare()
            self._t_prev = t_s
            self._contact = False
            self._norm = 0.0
            return TrocarOutput(t_s, np.zeros(3), 0.0, False, True)
        f = raw - self._bias
        self._raw_norm = _vnorm(f)
        gap_s = math.inf if self._t_prev is None else t_s - self._t_prev
        if self._filtered is None or self._t_prev is None:
            self._filtered = f
        else:
            # Exact discretisation of a first-order low-pass for an irregular period.
            a = 1.0 - math.exp(-2.0 * math.pi * self.config.cutoff_hz * (t_s - self._t_prev))
            self._filtered = self._filtered + a * (f - self._filtered)
        self._t_prev = t_s
        norm = self._norm = _vnorm(self._filtered)
        self._detect(t_s, norm, gap_s)
        return TrocarOutput(t_s, self._filtered.copy(), norm, self.in_contact, False)

    def reject(self, reason: str) -> None:
        """Count a sample rejected for ``reason``.

        The detector's pending state is kept: rejected samples interleaved with valid ones
        (a second publisher in another frame, a bridge delivering each sample twice)
        restarted it at every rejection, and a release that never completed left contact
        on in free air. A gap between two accepted samples longer than
        ``max_sample_gap_s`` restarts it instead (see :meth:`_detect`).
        """
        self.rejected += 1
        self.last_error = reason

    def _rejection(self, t_s: float, raw: Vec3, back_after_outlier: bool) -> str:
        """Why a sample at ``t_s`` [s] reading ``raw`` [N] is rejected, in words ("": it
        is accepted); ``back_after_outlier``: see :meth:`_back_after_outlier`."""
        c = self.config
        if raw.shape != (3,):
            return f"force of shape {raw.shape}; expected (3,)"
        # A non-finite sum: NaN or inf, or else values so large that the force limit
        # below rejects them anyway (cheaper than np.isfinite on three values).
        if not (math.isfinite(sum(raw.tolist())) and math.isfinite(t_s)):
            return "non-finite force or stamp (or a force whose sum overflows)"
        norm = _vnorm(raw)
        if norm > c.max_force_n:
            return f"|f| = {norm:.1f} N beyond max_force_n = {c.max_force_n:g} N"
        prev = self._t_prev
        if prev is not None and prev - c.restart_gap_s <= t_s <= prev:
            if back_after_outlier:
                # Rejecting this one would reject every sample until the clock caught up
                # with the outlier before it (up to restart_gap_s).
                return ""
            return f"stamp {t_s:.6f} s not after the last ({prev:.6f} s)"
        return ""

    def _note_jump(self, t_s: float, prev: float | None) -> None:
        """Remember the state before a sample at ``t_s`` [s] that jumps ahead of ``prev``:
        the next sample may show it an outlier."""
        c = self.config
        if prev is None or t_s - prev <= c.max_sample_gap_s:
            self._t_before_jump = self._jump_snapshot = self._jump_tare = None
            return
        self._t_before_jump, self._jump_tare = prev, None
        self._jump_snapshot = (
            None
            if self._tare_buf is not None
            else _Detector(self._filtered, self._since, self._contact, self._norm, self._raw_norm)
        )

    def _back_after_outlier(self, t_s: float) -> bool:
        """Whether ``t_s`` [s] goes on from the sample before the last, which had jumped
        ahead, within ``max_sample_gap_s`` of it: then the last was stamped ahead, not
        this one (a duplicate of the last, or a sample late after a real pause, is not)."""
        before, prev = self._t_before_jump, self._t_prev
        return (
            before is not None
            and prev is not None
            and before < t_s < prev
            and t_s - before <= self.config.max_sample_gap_s
        )

    def _discount_jump(self) -> None:
        """The last sample was stamped ahead: go on from the one before it, with the
        filter and detector as they were then (the outlier costs its own sample only)."""
        self.future_stamps += 1
        self._t_prev, self._t_before_jump = self._t_before_jump, None
        if self._jump_snapshot is not None:
            snapshot, self._jump_snapshot = self._jump_snapshot, None
            self._filtered, self._since, self._contact, self._norm, self._raw_norm = snapshot
        taken, self._jump_tare = self._jump_tare, None
        if taken is not None and taken[0] is self._tare_buf and len(taken[0]) == taken[1]:
            taken[0].pop()  # the outlier's force leaves the same tare's window

    def _finish_tare(self) -> None:
        """Take the window's mean as the bias if every block of it stayed near the mean;
        else abort: keep the old bias, or (no bias yet) collect a new window."""
        samples = np.array(self._tare_buf)  # (n, 3)
        mean = samples.mean(axis=0)  # (3,)
        blocks = np.array([b.mean(axis=0) for b in np.array_split(samples, TARE_BLOCKS)])
        wander = float(np.sqrt(((blocks - mean) ** 2).sum(axis=1)).max())
        # A commanded tare (there is a bias) whose steady window moves the bias by as much
        # as a contact saw one: a touch begun with the window, or a clock restart that
        # began it again while the tool pressed. (A drift that large was refused at the
        # command: the tared force was at the release threshold then.)
        moved = _vnorm(mean - self._bias) if self.tares_taken else 0.0
        if wander <= self.config.tare_tolerance_n and moved < self.config.contact_off_n:
            self._bias = mean
            self.tares_taken += 1
            self._tare_buf = None
        else:
            self.tares_aborted += 1
            # No bias yet: the start-up tare tries again. Not a restarted service's
            # commanded one: its next window could open on a press (review finding: the
            # window aborted by a touch began again in it, and learnt 2.3 N of tissue as
            # the bias); it stays untared, and the operator tares again.
            again = not self.tares_taken and not self.config.restarted
            self._tare_buf = [] if again else None
        self._filtered = None  # the filter restarts on the new (or old) bias
        self._since = -math.inf

    def _restart(self) -> None:
        """The sample clock jumped: forget the filter and the detector (not the bias); a
        tare in progress starts its window again."""
        self.clock_restarts += 1
        self._filtered, self._t_prev, self._t_before_jump = None, None, None
        self._jump_snapshot = self._jump_tare = None
        self._contact, self._since, self._norm, self._raw_norm = False, -math.inf, 0.0, 0.0
        if self._tare_buf is not None:
            self._tare_buf = []

    def _detect(self, t_s: float, norm_n: float, gap_s: float) -> None:
        """Debounced hysteresis on ``norm_n`` [N]; ``gap_s`` [s]: since the last accepted
        sample. A state pending across a gap longer than ``max_sample_gap_s`` starts again:
        it would be confirmed by the clock, not by the force."""
        c = self.config
        wants = norm_n > c.contact_on_n if not self._contact else norm_n >= c.contact_off_n
        if wants == self._contact:
            self._since = -math.inf
            return
        if self._since == -math.inf or gap_s > c.max_sample_gap_s:
            self._since = t_s
        if t_s - self._since >= c.debounce_s:
            self._contact = wants
            self._since = -math.inf


def _vnorm(v: Vec3) -> float:
    """‖v‖ computed as ``np.linalg.norm`` does (√(v·v)), minus its overhead (1 kHz)."""
    return math.sqrt(v.dot(v))
