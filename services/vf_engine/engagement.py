"""A fixture that starts rendering again fades in, instead of stepping its stiffness.

Eq. (27) tracks the desired stiffness with a feed-forward of its changes, so a desired
stiffness that jumps from 0 (a pose line engaging on its fit, or any fixture resuming
after a clutch, a lost operator or stale inputs) would put K_max times the tool's offset
on the surgeon's hand within one tick. The tank would pay for it (passivity holds either
way), but the surgeon would feel a pull towards a line the tool is not on yet. So from the
tick the fixture may render again, its stiffness follows a fade-in (19) of ``fade_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.vf_engine.shaping import fade_in, fade_in_start_for


@dataclass
class Engagement:
    """Fade-in factor of a fixture from the tick it may render again.

    Attributes:
        fade_s: Duration of the fade-in, in [s]; 0: render at once (a stiffness step).
        t_engaged_s: When it last started rendering, in [s]; ``inf`` while it may not,
            ``-inf`` for "long ago" (a run starts engaged: new fixtures fade in anyway).
    """

    fade_s: float
    t_engaged_s: float = -math.inf

    def beta(self, t_s: float, may_render: bool) -> float:
        """The factor in [0, 1] at time ``t_s`` [s] for a fixture that ``may_render``."""
        if not may_render:
            self.t_engaged_s = math.inf
            return 0.0
        if self.t_engaged_s == math.inf:
            self.t_engaged_s = t_s
        if self.fade_s == 0.0 or t_s - self.t_engaged_s >= self.fade_s:
            return 1.0
        return fade_in(t_s, self.t_engaged_s, self.fade_s)

    def held(self, t_s: float, may_render: bool, factor_s: float) -> float:
        """The factor at ``t_s`` [s] while the fixture fades out: never above
        ``factor_s``, the factor of the tick before, so that it cannot rise while
        (18) lowers the temporal factor; a later fade-in goes on from where it stood.
        (Left rising, a switch begun while it was low, or selected during a clutch,
        climbed back to 90 % of K_max in mode off: review finding.)"""
        factor = min(self.beta(t_s, may_render), factor_s)
        if may_render and self.fade_s > 0.0 and factor < 1.0:
            self.t_engaged_s = fade_in_start_for(t_s, factor, self.fade_s)
        return factor

    def interrupt(self) -> None:
        """The fixture stopped rendering (a zero command): the next render fades in."""
        self.t_engaged_s = math.inf
