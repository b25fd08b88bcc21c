"""Parameters of the trocar sensor's tare, filter and contact detector, validated."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

# A tare's window is checked for steadiness in this many blocks: each block's mean must
# stay within tare_tolerance_n of the window's mean. A touch of F over a share p of the
# window moves the blocks by max(p, 1 − p) F ≥ F / 2 from the mean and the bias by p F, so
# an accepted tare has learnt at most tare_tolerance_n of a touch (at the simulator's
# 0.02 N noise a block of 10 samples wanders by ~0.01 N).
TARE_BLOCKS = 20


class TrocarConfig(BaseModel):
    """Filter and detector parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cutoff_hz: float = Field(30.0, gt=0.0, le=500.0, description="first-order low-pass [Hz]")
    contact_on_n: float = Field(0.5, gt=0.0, le=20.0, description="δ: contact above [N]")
    # > 0: at 0 the release test (norm ≥ 0) always holds and contact would never end.
    contact_off_n: float = Field(0.35, gt=0.0, le=20.0, description="contact ends below [N]")
    debounce_s: float = Field(0.01, ge=0.0, le=1.0, description="state must hold this long [s]")
    max_sample_gap_s: float = Field(
        0.005,
        gt=0.0,
        le=1.0,
        description="longest time between two accepted samples that a pending contact "
        "change may span [s]; a longer gap (rejected samples, a pause) restarts it. Above "
        "the sensor's period (1 ms at 1 kHz)",
    )
    tare_samples: int = Field(
        200, ge=TARE_BLOCKS, le=100000, description="samples averaged by a tare"
    )
    tare_tolerance_n: float = Field(
        0.1,
        gt=0.0,
        le=5.0,
        description="how far a block of a tare's window may wander from its mean [N]: the "
        "most of a touch an accepted tare can learn; above the sensor's noise, below δ",
    )
    max_force_n: float = Field(
        50.0, gt=0.0, le=1000.0, description="raw readings (bias included) beyond: rejected [N]"
    )
    frame_id: str | None = Field(
        "PSM1",
        max_length=256,
        description="the frame the raw wrench must be expressed in (the slave's base frame, "
        "where the engine reads the contact force); a wrench in another frame is rejected "
        "and counted; None accepts any",
    )
    restart_gap_s: float = Field(
        0.5,
        gt=0.0,
        le=60.0,
        description="a jump of the sample clock longer than this, either way, restarts the "
        "filter and the contact detector [s]; shorter backward steps are rejected, except one "
        "that shows the sample before it stamped ahead (counted in future_stamps)",
    )

    restarted: bool = Field(
        False,
        description="replaces a trocar service that ran (set by `pvf trocar` from "
        "$PVF_RESTARTS): the tool may be in tissue, so no tare at start, and no contact is "
        "reported until a commanded tare (`pvf tare`, the tool free) gives a bias",
    )

    @model_validator(mode="after")
    def _hysteresis(self) -> TrocarConfig:
        if not self.contact_off_n < self.contact_on_n:
            raise ValueError(
                f"contact_off_n ({self.contact_off_n}) must be below contact_on_n "
                f"({self.contact_on_n})"
            )
        if not self.tare_tolerance_n < self.contact_off_n:
            # Else an accepted tare could learn a touch the detector would call contact.
            raise ValueError(
                f"tare_tolerance_n ({self.tare_tolerance_n}) must be below contact_off_n "
                f"({self.contact_off_n})"
            )
        if not self.max_force_n > self.contact_on_n:
            raise ValueError(
                f"max_force_n ({self.max_force_n}) must be above contact_on_n "
                f"({self.contact_on_n}): no contact could be detected"
            )
        return self
