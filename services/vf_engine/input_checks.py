"""Whether an engine tick may compute a fixture force from its inputs at all."""

from __future__ import annotations

import math

from services.vf_engine.io_types import EngineInputs
from services.vf_engine.tank import Report


def withheld_because(report: Report, inp: EngineInputs) -> str:
    """Why no fixture force may be computed this tick ("" if it may)."""
    if report is Report.RESTART:
        return "master restarted"  # a new master starts from nothing: so does the engine
    if report is Report.STALE:
        return "master report not newer"
    if not inp.inputs_fresh:
        return "inputs stale"
    if not inp.master_rendering:
        return "master not rendering a fresh command"
    return ""


def finite_inputs(inp: EngineInputs) -> bool:
    """Whether every number of ``inp`` the engine computes with is finite (one sum:
    NaN and inf propagate through it). The node's decoders already reject non-finite
    messages; this guards the core on its own."""
    r = inp.master
    total = (
        r.spring_energy_j
        + r.work_j
        + r.dissipated_j
        + sum(r.x_m.tolist())
        + sum(inp.master_velocity_m_per_s.tolist())
        + sum(inp.slave_tip_m.tolist())
        + sum(inp.contact_force_n.tolist())
    )
    inherited = 0.0 if inp.predecessor_tank_j is None else inp.predecessor_tank_j
    cut = inp.master_cut_stiffness_n_per_m  # (inf: no cut)
    return math.isfinite(total + inherited) and not math.isnan(cut)
