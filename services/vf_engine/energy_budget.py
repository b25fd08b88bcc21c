"""How much spring the tank can pay for: the stiffness an energy buys, and the reserve
kept for what the master's next ticks may drain before the engine sees them (SPEC §3.5)."""

from __future__ import annotations

import math

from services.vf_engine.config import EngineConfig


def reserve_j(
    config: EngineConfig,
    dt_s: float,
    speed_m_per_s: float,
    k_cand_n_per_m: float,
    rho_m: float,
    f_now_n: float,
) -> float:
    """Energy in [J] set aside for what the next ticks may drain before they are seen.

    Two terms: the zero-order-hold leak ½ k ‖Δx‖² of each master tick until the next
    command, and the change of spring force (from ``f_now_n``, the force of the command
    in flight, to k ρ) times the distance travelled while the command is in flight.
    ``dt_s`` is the engine's period [s], ``speed_m_per_s`` the handle's speed.
    """
    horizon_s = dt_s + config.command_lag_s
    ticks = horizon_s / config.dt_master_s
    step = speed_m_per_s * config.dt_master_s
    df = abs(k_cand_n_per_m * rho_m - f_now_n)
    return ticks * 0.5 * k_cand_n_per_m * step * step + df * speed_m_per_s * horizon_s + 1e-6


def stiffness_for_energy(energy_j: float, rho_m: float, max_force_n: float) -> float:
    """Largest k whose saturated spring stretched by ρ stores at most ``energy_j`` [J]."""
    if energy_j <= 0.0:
        return 0.0
    if rho_m <= 1e-12:
        return math.inf
    if energy_j <= 0.5 * max_force_n * rho_m:  # below saturation: V = ½ k ρ²
        return 2.0 * energy_j / (rho_m * rho_m)
    denom = max_force_n * rho_m - energy_j  # saturated: V = F ρ − F²/(2k)
    return math.inf if denom <= 0.0 else max_force_n**2 / (2.0 * denom)
