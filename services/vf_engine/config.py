"""Typed parameters of the VF engine core (defaults: the paper's, SPEC §4)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

from services.vf_engine.render import SpringLimits
from services.vf_engine.tank import TankLaw, TankParams


class EngineConfig(BaseModel):
    """Every tunable of one VF engine; validated, so a bad value names its field and range."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mass_kg: float = Field(1.5, gt=0.0, le=20.0, description="rendered master mass m_ii [kg]")
    k_max_n_per_m: float = Field(600.0, gt=0.0, le=2000.0, description="K_max [N/m]")
    full_radius_m: float = Field(0.005, ge=0.0, le=0.1, description="d [m], master space")
    vanish_radius_m: float = Field(0.02, gt=0.0, le=0.2, description="l [m], master space")
    fade_out_s: float = Field(2.5, gt=0.0, le=30.0, description="t_i − t_s [s]")
    fade_in_s: float = Field(2.5, gt=0.0, le=30.0, description="t_f − t_i [s]")
    stiffness_gain_per_s: float = Field(20.0, gt=0.0, le=150.0, description="Λ_k of (27) [1/s]")
    pose_gain_position_per_s: float = Field(1.5, gt=0.0, le=50.0, description="Λ_p [1/s]")
    pose_gain_orientation_per_s: float = Field(1.5, gt=0.0, le=50.0, description="Λ_o [1/s]")
    pose_points: int = Field(50, ge=3, le=5000, description="n_p, points of a pose fit")
    pose_engage_on_fit: bool = Field(
        True,
        description="pose mode: render the line only once it sits on a fit of the "
        "surgeon's own points (False: at once, on the predefined line)",
    )
    engage_fade_s: float = Field(
        0.5,
        ge=0.0,
        le=10.0,
        description="fade-in (19) of a fixture that starts rendering again (a pose line "
        "engaging; any fixture after a clutch or stale inputs) [s]; 0: a stiffness step",
    )
    pose_lock_on_m: float = Field(
        2.5e-4, ge=0.0, le=0.01, description="gap to the fit that engages the line [m], slave"
    )
    pose_lock_off_m: float = Field(
        1.5e-3, gt=0.0, le=0.05, description="gap to the fit that releases the line [m], slave"
    )
    pose_lock_span_m: float = Field(
        0.02, ge=0.0, le=0.2, description="extent of the fitted points to engage [m], slave"
    )
    # 2 mm: a turn, well above jitter along the line (pose-adaptation run, seed 1: guided
    # error 0.188 → 0.153 mm; 0.5 mm gave 0.152 mm).
    pose_lock_retrace_m: float = Field(
        0.002,
        ge=0.0,
        le=0.5,
        description="how far the fitted points must have come back on themselves along the "
        "line (a stroke turned back) to engage [m], slave; 0: no back-and-forth",
    )
    pose_point_spacing_m: float = Field(
        1e-3, ge=0.0, le=0.01, description="spacing of the pose-fit points [m], slave"
    )
    point_spacing_m: float = Field(5e-4, ge=0.0, le=0.01, description="de-dup distance [m]")
    line_length_m: float = Field(0.12, gt=0.0, le=1.0, description="line fixture length [m]")
    free_normal: bool = Field(True, description="leave the surface normal unconstrained")
    curve_m: int | None = Field(None, ge=4, le=200, description="spline basis size M")
    curve_rho: float = Field(0.0, ge=-15.0, le=15.0, description="ALGLIB rho")
    min_curve_points: int = Field(8, ge=4, le=1000, description="points needed for a curve")
    tank_law: TankLaw = TankLaw.PORT
    tank_charge_damping_n_s_per_m: float = Field(
        5.0,
        ge=0.0,
        le=50.0,
        description="least damping on the constrained axes while the tank holds the "
        "stiffness, so that an empty tank refills even at zero stiffness [N s/m]; 0: none",
    )
    tank_upper_j: float = Field(0.01, gt=0.0, le=1.0, description="T̄ [J]")
    tank_lower_j: float = Field(0.002, gt=0.0, le=1.0, description="ε [J]")
    tank_initial_j: float | None = Field(
        None, description="T_0 [J], within [tank_lower_j, tank_upper_j]; None: T̄ (SPEC §3.5)"
    )
    max_spring_force_n: float = Field(8.0, gt=0.0, le=30.0)
    max_damping_force_n: float = Field(4.0, gt=0.0, le=30.0)
    dt_master_s: float = Field(0.001, gt=0.0, le=0.01, description="master tick [s]")
    command_lag_s: float = Field(0.002, ge=0.0, le=0.1, description="command → master [s]")

    @model_validator(mode="after")
    def _ordered(self) -> EngineConfig:
        if not self.full_radius_m < self.vanish_radius_m:
            raise ValueError(
                f"full_radius_m ({self.full_radius_m}) must be below vanish_radius_m "
                f"({self.vanish_radius_m})"
            )
        if not self.pose_lock_on_m < self.pose_lock_off_m:
            raise ValueError(
                f"pose_lock_on_m ({self.pose_lock_on_m}) must be below pose_lock_off_m "
                f"({self.pose_lock_off_m})"
            )
        if not self.tank_lower_j < self.tank_upper_j:
            raise ValueError(
                f"tank_lower_j ({self.tank_lower_j}) must be below tank_upper_j "
                f"({self.tank_upper_j})"
            )
        t0 = self.tank_initial_j
        if t0 is not None and not self.tank_lower_j <= t0 <= self.tank_upper_j:
            raise ValueError(
                f"tank_initial_j = {t0} is out of range; valid: [tank_lower_j, tank_upper_j]"
                f" = [{self.tank_lower_j}, {self.tank_upper_j}]"
            )
        return self

    @property
    def tank(self) -> TankParams:
        """The tank thresholds as the tank takes them."""
        return TankParams(
            upper_j=self.tank_upper_j, lower_j=self.tank_lower_j, initial_j=self.tank_initial_j
        )

    @property
    def limits(self) -> SpringLimits:
        """Force and stiffness saturations of the rendered spring."""
        return SpringLimits(
            max_spring_force_n=self.max_spring_force_n,
            max_damping_force_n=self.max_damping_force_n,
            max_stiffness_n_per_m=self.k_max_n_per_m,
        )
