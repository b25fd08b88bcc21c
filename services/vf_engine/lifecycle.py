"""The fixture's life cycle: modes, the coag pedal, recording, fitting, switching (SPEC §3.6).

- ``off``: no fixture force; ``pose``: a predefined line, refitted on the newest n_p
  interaction points and tracked; ``geometry``: hold-to-redraw on the coag pedal.
- A fixture is replaced only once the applied stiffness is zero: the old one fades out
  (18), the new one fades in (19).
Pure state machine; the engine core (``core.py``) asks it what to render.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from services.vf_engine.config import EngineConfig
from services.vf_engine.curve import fit_curve
from services.vf_engine.errors import VFError
from services.vf_engine.fixture import Fixture, FixtureKind
from services.vf_engine.io_types import EngineInputs, Mode, Phase
from services.vf_engine.line import LineFixture, fit_line_pose
from services.vf_engine.pose_lock import PoseLock, retrace_m
from services.vf_engine.recorder import InteractionRecorder
from services.vf_engine.shaping import fade_in, fade_in_start_for, fade_out, fade_out_start_for

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]
POSE_FIT_FAILED = "pose fit failed"


class FixtureLifecycle:
    """Which fixture exists, which is pending, and where the fades stand.

    Args:
        config: Engine parameters.
        initial_line: Predefined line for pose mode (slave frame), or ``None``.
    """

    def __init__(self, config: EngineConfig, initial_line: LineFixture | None):
        self.config = config
        self._initial_line = initial_line
        self.pose_points = InteractionRecorder(spacing_m=config.pose_point_spacing_m)
        self.drawing = InteractionRecorder(spacing_m=config.point_spacing_m)
        self._mode = Mode.OFF
        self._phase = Phase.NO_FIXTURE
        self._fixture: Fixture | None = None
        self._pending: Fixture | None = None
        self._versions = 0
        self._t_fade_in = -math.inf
        self._t_fade_out = math.inf
        self._coag_prev = False
        # What a drawing that fits nothing falls back to: the fixture fading back in (it
        # was active at the press), or the switch the press interrupted, with its pending
        # fixture (None: the fixture was on its way out, e.g. pose mode being left).
        self._resume_switch: tuple[bool, Fixture | None] = (False, None)
        self.last_error = ""
        self.pose_target: tuple[Vec3, Mat3] | None = None
        self._pose_fit_count = -1  # recorder count at the last pose fit
        self._contact_prev = False
        self.pose_lock = PoseLock(
            config.pose_lock_on_m,
            config.pose_lock_off_m,
            config.pose_lock_span_m,
            config.pose_lock_retrace_m,
        )
        self.pose_span_m = 0.0  # extent of the points of the newest pose fit, along it [m]
        self.pose_retrace_m = 0.0  # how far they came back on themselves along it [m]

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def phase(self) -> Phase:
        return self._phase

    @property
    def fixture(self) -> Fixture | None:
        """The fixture rendered now, if any."""
        return self._fixture

    @fixture.setter
    def fixture(self, value: Fixture) -> None:
        # The engine accepts a (tank-limited) pose step of the same fixture.
        self._fixture = value

    def record(self, inp: EngineInputs, outside: bool = False) -> None:
        """Keep the tool tip as an interaction point while in contact.

        ``outside``: the tool is beyond the fixture's vanishing radius. A contact that
        starts there, away from the newest pose point too, is work in a new region (SPEC
        §3.6), so the pose fit restarts from its points rather than averaging them with
        the region left behind. Near it, the tool only lifted off for a moment: judged by
        the line alone, which has not come to a new region yet, every brief lift there
        threw the region's own points away, and the line never came (review finding: one
        20 ms lift a second kept the stiffness at 0 for good).
        """
        onset = inp.contact and not self._contact_prev
        self._contact_prev = inp.contact
        if not inp.contact:
            return
        if onset and outside and self._mode is Mode.POSE and self._away_from_points(inp):
            self.pose_points.clear()
            self.pose_target = None
            self.pose_lock.release()
        self.pose_points.offer(inp.slave_tip_m, inp.contact_force_n)
        if self._phase is Phase.RECORDING:
            self.drawing.offer(inp.slave_tip_m, inp.contact_force_n)

    def _away_from_points(self, inp: EngineInputs) -> bool:
        """Whether the tip is beyond the vanishing radius (in slave terms) from the newest
        pose point, or there is none."""
        last = self.pose_points.last_m
        if last is None:
            return True
        tip = np.asarray(inp.slave_tip_m, dtype=np.float64).tolist()
        return math.dist(tip, last) > self.config.vanish_radius_m * inp.teleop.scale

    def update(self, inp: EngineInputs, k_applied: float) -> bool:
        """Follow the mode and the pedal; swap fixtures only at zero applied stiffness.

        Returns:
            True if the rendered fixture changed (warm starts must be dropped).
        """
        swapped = False
        t = inp.t_s
        if inp.mode is not self._mode:
            beta = self.beta_time(t)  # in the mode being left
            self._mode = inp.mode
            if inp.mode is Mode.POSE:
                # Pose mode starts from its predefined line, fitted to the work done in
                # it: points kept from another mode (another task, another region)
                # would pull the first fit towards them.
                self.pose_points.clear()
                self.pose_target = None
                self.pose_lock.release()
            self._pending = self._initial_line_fixture() if inp.mode is Mode.POSE else None
            self._begin_switch(t, k_applied, beta)
            # A coag pedal already held on entering geometry mode starts a drawing, as a
            # press there would (else the held pedal recorded nothing).
            self._coag_prev = False
        if self._mode is Mode.GEOMETRY:
            self._pedal(inp.coag_pressed, t, k_applied)
        self._coag_prev = inp.coag_pressed
        if self._phase is Phase.SWITCHING and k_applied <= 0.0 and self.beta_time(t) == 0.0:
            self._fixture, self._pending = self._pending, None
            swapped = True
            self._phase = Phase.ACTIVE if self._fixture is not None else Phase.NO_FIXTURE
            self._t_fade_in, self._t_fade_out = t, math.inf
        if self._mode is Mode.POSE:
            self._adapt_pose_target(t)
        return swapped

    def _begin_switch(self, t: float, k_applied: float, beta: float) -> None:
        """Start fading the rendered fixture out, from ``beta``, its temporal factor now.

        A fade-out already under way (switching, or recording a drawing) goes on as it
        is; one begun part-way through a fade-in starts from where that stood. Starting
        it at 1 instead would step the stiffness up, through the feed-forward of (27),
        at the very moment the fixture is meant to go away.
        """
        if self._fixture is None and k_applied <= 0.0:
            self._t_fade_out = -math.inf  # nothing to fade: switch at once
        elif self._phase not in (Phase.SWITCHING, Phase.RECORDING):
            self._t_fade_out = fade_out_start_for(t, beta, self.config.fade_out_s)
        self._phase = Phase.SWITCHING

    def _pedal(self, pressed: bool, t: float, k_applied: float) -> None:
        if pressed and not self._coag_prev:
            self.drawing.clear()
            self._resume_switch = (self._phase is Phase.SWITCHING, self._pending)
            self._pending = None
            self._begin_switch(t, k_applied, self.beta_time(t))
            self._phase = Phase.RECORDING
        elif not pressed and self._coag_prev and self._phase is Phase.RECORDING:
            self._pending = self._fit_drawing()
            switching, pending = self._resume_switch
            if self._pending is None and switching:
                # No new fixture, and the press came during a switch: that switch goes on
                # (a fixture being removed is not brought back by a tap).
                self._pending, self._phase = pending, Phase.SWITCHING
            elif self._pending is None and self._fixture is not None:
                # No new fixture (a tap, too few points, a failed fit): the old one fades
                # back in from where its fade-out stands, not from zero.
                beta = self.beta_time(t)
                self._phase, self._t_fade_out = Phase.ACTIVE, math.inf
                self._t_fade_in = fade_in_start_for(t, beta, self.config.fade_in_s)
            else:
                self._phase = Phase.SWITCHING

    def _fit_drawing(self) -> Fixture | None:
        pts = self.drawing.points()
        c = self.config
        if len(pts) < c.min_curve_points:
            self.last_error = f"drawing has {len(pts)} points; a curve needs {c.min_curve_points}"
            return None
        try:
            curve = fit_curve(pts, m=c.curve_m, rho=c.curve_rho)
        except (VFError, ValueError) as exc:  # (numpy's and scipy's LinAlgError included)
            # No new fixture: SciPy's own refusals (e.g. cho_factor's "must not contain
            # infs or NaNs") had escaped the engine's step at every tick (fuzz finding).
            self.last_error = f"curve fit failed: {exc}"
            return None
        self.last_error = ""
        self._versions += 1
        return Fixture(
            FixtureKind.CURVE, curve, self.drawing.mean_normal(), c.free_normal, self._versions
        )

    def _initial_line_fixture(self) -> Fixture | None:
        line = self._initial_line
        if line is None:
            return None
        self._versions += 1
        return Fixture(
            FixtureKind.LINE, line, line.R[:, 2], self.config.free_normal, self._versions
        )

    def _adapt_pose_target(self, t: float) -> None:
        """Refit the line on the newest n_p points; start a fixture from the first fit."""
        c = self.config
        if self.pose_points.total_recorded == self._pose_fit_count:
            return  # no new point since the last fit: the target stands
        self._pose_fit_count = self.pose_points.total_recorded
        n = min(len(self.pose_points), c.pose_points)
        if n < min(c.pose_points, 10):
            self.pose_target = None
            return
        pts = self.pose_points.points(last=c.pose_points)
        # The fit's signs follow the line it will move: the rendered one, or, while a
        # curve of geometry mode still fades out, the predefined line waiting for it (a
        # curve's Γ'(0) could flip the target, turning the line the long way round).
        line = next(
            (
                f.geometry
                for f in (self._fixture, self._pending)
                if f is not None and isinstance(f.geometry, LineFixture)
            ),
            None,
        )
        prev = None if line is None else line.d1(0.0)
        prev_normal = None if line is None else line.R[:, 2]
        try:
            origin, R = fit_line_pose(
                pts, self.pose_points.mean_normal(last=c.pose_points), prev, prev_normal
            )
        except VFError as exc:
            self.last_error = f"{POSE_FIT_FAILED}: {exc}"
            self.pose_target = None
            return
        if self.last_error.startswith(POSE_FIT_FAILED):
            self.last_error = ""
        self.pose_target = (origin, R)
        along = (pts - origin) @ R[:, 1]  # (N,) [m]
        self.pose_span_m = float(along.max() - along.min())
        self.pose_retrace_m = retrace_m(along)
        if self._fixture is None and self._phase is Phase.NO_FIXTURE:
            self._versions += 1
            line = LineFixture(origin, R, c.line_length_m)
            self._fixture = Fixture(FixtureKind.LINE, line, R[:, 2], c.free_normal, self._versions)
            self._phase, self._t_fade_in = Phase.ACTIVE, t

    def shift_clock(self, offset_s: float) -> None:
        """Move the fades' times by ``offset_s`` [s] (the clock jumped; ±inf stay)."""
        self._t_fade_in += offset_s
        self._t_fade_out += offset_s

    def beta_time(self, t: float) -> float:
        """Temporal shaping now: fade-out (18) while switching or recording, fade-in (19)."""
        c = self.config
        if self._phase in (Phase.SWITCHING, Phase.RECORDING):
            return (
                fade_out(t, self._t_fade_out, c.fade_out_s)
                if math.isfinite(self._t_fade_out)
                else 0.0
            )
        if self._phase is Phase.ACTIVE and self._mode is not Mode.OFF:
            if t - self._t_fade_in >= c.fade_in_s:
                return 1.0  # faded in: what fade_in gives there, without its checks per tick
            return fade_in(t, self._t_fade_in, c.fade_in_s)
        return 0.0
