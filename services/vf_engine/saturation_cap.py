"""A ceiling on the engine's stiffness while the master's joints cut the fixture.

When the MTM's joint torques cannot fit the fixture, the master renders a share α of it
(the spring α k) and reports the stiffness α k it rendered. Its α coming back to 1 would be
a stiffness increase no tank gated, so the engine asks no more than that, and holds that
ceiling for ``hold_s`` after the last cut, so that it does not rise straight back into the
joints' limits and cut again (a chatter of ~20 N/m at 100 Hz, seen as the surgeon pulled
out of a line). After the hold, the stiffness rises again through the engine's own
tracking law, which its tank gates. Lowering the stiffness is always passive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class SaturationCap:
    """Args:
    hold_s: How long the ceiling holds after the master last reported a cut, in [s].
    """

    hold_s: float = 0.1
    _ceiling: float = field(default=math.inf, init=False)
    _until_s: float = field(default=-math.inf, init=False)

    def limit(self, t_s: float, k_cut: float, k_cand: float) -> float:
        """The stiffness [N/m] to ask at ``t_s`` [s]: ``k_cand`` under the ceiling.

        Args:
            k_cut: The least stiffness the master rendered on a cut tick since its last
                report [N/m] (inf: no cut). Absolute: α times the engine's own newest
                stiffness, already lowered after the first report of a cut, compounded to
                α² at the next (review finding).
            k_cand: The stiffness the engine would ask otherwise [N/m].
        """
        if k_cut < math.inf:
            self._ceiling = min(self._ceiling, k_cut)
            self._until_s = t_s + self.hold_s
        elif t_s >= self._until_s:
            self._ceiling = math.inf
        return min(k_cand, self._ceiling)

    def shift_clock(self, offset_s: float) -> None:
        """Move the hold's end by ``offset_s`` [s] (the clock jumped)."""
        self._until_s += offset_s
