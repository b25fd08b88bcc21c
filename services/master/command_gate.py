"""Which stiffness a fixture command may render at a master tick (pure, no I/O).

A stale command is faded out, never kept: past ``command_timeout_s`` its stiffness falls
to zero over ``stale_fade_s`` (SPEC: "stale fixture command → the master fades the
fixture out"; lowering the stiffness releases spring energy, so the fade is passive), and
it is ignored outright once older than ``command_timeout_s + stale_fade_s`` or when
stamped in the future.

Once a stale episode has begun, a command may raise the stiffness again only if it was
stamped at or after the episode's first stale tick. The engine stamps a command with the
time of the master report it was computed from, and every report of the episode says
``command_fresh = False``, on which the engine starts again from zero stiffness: such a
command fades the fixture back in. A command computed before the engine could know (in
flight when the fade began) would step the stiffness back up on the hand and spend tank
energy the engine did not budget for (the fade's released energy may have been discarded
at a full tank), so it is rendered no stiffer than the last tick and the episode goes on.
So is a command stamped later than it arrived (it was stamped in the future, on no report
of this master), and any command that is not fresh: a stale command only ever fades.

After the joints cut the fixture (a share α < 1 of it rendered), no tick renders stiffer
than the one before until a command computed from a report of the cut arrives: α back at
1 on the next tick, under the same command, was a rise no tank gated (review finding: the
spring's 20 mJ counted released at the cut's report, then back on the hand, the tank at
−10.3 mJ). The share the master reports counts that cap (:attr:`CommandGate.cap_share`).
"""

from __future__ import annotations

import math

from services.vf_engine.io_types import FixtureCommand


class CommandGate:
    """The command rules of one master (see the module docstring).

    Args:
        timeout_s: A command older than this is stale, in [s].
        fade_s: A stale command's stiffness fades to zero over this, in [s].
        max_stiffness_n_per_m: No command renders stiffer, in [N/m].

    Attributes:
        k_rendered: The stiffness the last tick rendered, after every cut [N/m].
        stale_since_s: The first tick of the stale episode under way [s], or None.
        cut_at_s: The newest tick the joints cut the fixture [s], while its cap holds.
        cap_share: This tick's stiffness under the cut's cap over the one asked (1: none).
    """

    def __init__(self, timeout_s: float, fade_s: float, max_stiffness_n_per_m: float) -> None:
        self.timeout_s, self.fade_s = timeout_s, fade_s
        self.max_stiffness_n_per_m = max_stiffness_n_per_m
        self.k_rendered = 0.0
        self.stale_since_s: float | None = None
        self.cut_at_s: float | None = None
        self.cap_share = 1.0
        self._command_stamp_s = math.nan  # stamp of the newest command seen [s] ...
        self._command_arrived_s = math.nan  # ... and the tick it first arrived [s]

    def rendered(self, t_s: float, k: float, cut: bool) -> None:
        """The tick at ``t_s`` [s] rendered ``k`` [N/m], after the joints' cut and the
        non-finite fallback (what a stale command, or one under the cut's cap, may never
        exceed: capped against the one asked for, a command that stopped coming stepped
        back up once a cut ended, 0 → 491 N/m: review finding); ``cut``: the joints cut it."""
        self.k_rendered = k
        if cut:
            self.cut_at_s = t_s

    def begin_episode(self, t_s: float, first_tick: bool = False) -> None:
        """Nothing rendered now may be raised again but by a command computed after
        ``t_s`` [s]: a (re)started master's first tick, a tick the arm took no commands
        (a spell begun on an old clock is ended by no command of a new one: review
        finding), the episode under way kept otherwise."""
        if first_tick or self.stale_since_s is None:
            self.stale_since_s = t_s

    def restart_clock(self) -> None:
        """Forget the stamps of the old clock (see :meth:`MasterCore.restart_clock`)."""
        self._command_stamp_s = self._command_arrived_s = math.nan
        self.cut_at_s = None  # (a first tick renders nothing before a new command anyway)

    def stiffness(self, t_s: float, command: FixtureCommand | None) -> tuple[float, bool]:
        """(stiffness to render [N/m], whether the command is fresh) at ``t_s`` [s].

        A command that is not fresh never renders stiffer than the last tick (it only
        fades), and a stale episode ends only on a fresh command stamped within it and no
        later than it first arrived here: the engine stamps a command with the time of the
        master report it was computed from, so a command stamped after its arrival (a
        future-stamped one, trusted once the clock caught up with it) came from no report
        of this master, and one stamped before the episode was computed before the fade.
        """
        if command is not None and not math.isfinite(command.t_s + command.stiffness_n_per_m):
            # No command (the wire's decoders keep NaN out; this guards the core on its
            # own), before its stamp is stored: min/max pass a NaN through, a NaN kept as
            # the last rendered stiffness disabled the stale cap (min(k, nan) is k), and a
            # NaN kept as the newest stamp gave the next command a fresh arrival, which
            # then ended a stale episode at full stiffness (review findings).
            command = None
        k, fresh = self._watchdog(t_s, command)
        if command is not None and command.t_s != self._command_stamp_s:
            self._command_stamp_s, self._command_arrived_s = command.t_s, t_s
        since = self.stale_since_s
        if not fresh:
            k = min(k, self.k_rendered)
            if since is None:
                self.stale_since_s = t_s
        elif since is not None and command is not None:  # (fresh implies a command)
            if since <= command.t_s <= self._command_arrived_s:
                self.stale_since_s = None
            else:
                k, fresh = min(k, self.k_rendered), False
        cut, self.cap_share = self.cut_at_s, 1.0
        if cut is not None and command is not None:
            if cut <= command.t_s <= self._command_arrived_s:
                self.cut_at_s = None  # the engine has seen the cut, and gates any rise
            elif k > self.k_rendered:
                self.cap_share, k = self.k_rendered / k, self.k_rendered
        return k, fresh

    def _watchdog(self, t_s: float, command: FixtureCommand | None) -> tuple[float, bool]:
        """The command's stiffness [N/m] faded by its age, and whether it is fresh."""
        if command is None:
            return 0.0, False
        age = t_s - command.t_s
        k = min(max(command.stiffness_n_per_m, 0.0), self.max_stiffness_n_per_m)
        if age < -self.timeout_s:
            return 0.0, False  # stamped in the future: another clock, never trusted
        if age <= self.timeout_s:
            return k, True
        u = (age - self.timeout_s) / self.fade_s
        if u >= 1.0:
            return 0.0, False
        return k * 0.5 * (1.0 + math.cos(math.pi * u)), False
