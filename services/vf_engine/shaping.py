"""Spatial and temporal shaping of the fixture stiffness, eqs. (15), (18), (19).

All three are raised-cosine blends with values in [0, 1] and continuous first
derivatives at their break points, so the desired stiffness k_d = β_space β_time K_max
(14) never jumps.
"""

from __future__ import annotations

import math

from services.vf_engine.errors import InvalidInputError


def spatial_beta(rho_m: float, d_m: float, l_m: float) -> float:
    """Spatial shaping β(ρ) of eq. (15), with the cases in their intended order.

    Args:
        rho_m: Distance ‖x̃‖ from the fixture on the constrained axes, in [m].
        d_m: Full-stiffness radius, in [m] (paper: 0.005).
        l_m: Vanishing radius, in [m] (paper: 0.02); must exceed ``d_m``.

    Returns:
        1 for ρ ≤ d, ½(1 + cos(π(ρ − d)/(l − d))) for d < ρ < l, 0 for ρ ≥ l.
    """
    if not 0.0 <= d_m < l_m:
        raise InvalidInputError(f"radii must satisfy 0 <= d_m < l_m, got d_m={d_m}, l_m={l_m}")
    if rho_m <= d_m:
        return 1.0
    if rho_m >= l_m:
        return 0.0
    return 0.5 * (1.0 + math.cos(math.pi * (rho_m - d_m) / (l_m - d_m)))


def fade_out(t_s: float, t_start_s: float, duration_s: float) -> float:
    """Temporal fade-out β(t) of eq. (18): 1 before ``t_start_s``, 0 after the fade.

    Args:
        t_s: Current time, in [s].
        t_start_s: Time t_s at which the fade starts, in [s].
        duration_s: t_i − t_s, in [s]; must be > 0 (paper: 2.5).
    """
    u = _progress(t_s, t_start_s, duration_s)
    return 0.5 * (1.0 + math.cos(math.pi * u))


def fade_in(t_s: float, t_start_s: float, duration_s: float) -> float:
    """Temporal fade-in β(t) of eq. (19): 0 before ``t_start_s``, 1 after the fade.

    Args:
        t_s: Current time, in [s].
        t_start_s: Time t_i at which the fade starts, in [s].
        duration_s: t_f − t_i, in [s]; must be > 0 (paper: 2.5).
    """
    u = _progress(t_s, t_start_s, duration_s)
    return 0.5 * (1.0 - math.cos(math.pi * u))


def fade_out_start_for(t_s: float, beta: float, duration_s: float) -> float:
    """The start time [s] of a fade-out (18) that stands at ``beta`` ∈ [0, 1] at ``t_s``:
    a fade-out begun from a partial value (a fade-in cut short) continues from it."""
    u = math.acos(min(1.0, max(-1.0, 2.0 * beta - 1.0))) / math.pi
    return t_s - u * duration_s


def fade_in_start_for(t_s: float, beta: float, duration_s: float) -> float:
    """The start time [s] of a fade-in (19) that stands at ``beta`` ∈ [0, 1] at ``t_s``:
    a fade-in begun from a partial value (a fade-out cut short) continues from it."""
    u = math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * beta))) / math.pi
    return t_s - u * duration_s


def _progress(t_s: float, t_start_s: float, duration_s: float) -> float:
    if not (duration_s > 0.0 and math.isfinite(duration_s)):
        raise InvalidInputError(f"duration_s = {duration_s!r} is out of range; valid: (0, inf)")
    return min(1.0, max(0.0, (t_s - t_start_s) / duration_s))
