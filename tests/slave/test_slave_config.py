"""Configurations that set motion limits are validated: a negative joint-speed limit would
drive the joint instead of bounding it, a matrix that is no rotation would map the MTM's
directions into nonsense. Errors name the field and the valid range."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from services.slave.node import SlaveConfig
from services.vf_engine.node import EngineNodeConfig

SPEEDS = (2.0, 2.0, 0.3, 4.0, 4.0, 4.0)


@pytest.mark.parametrize("bad", [-1.0, 0.0, math.nan, math.inf, 1e9])
def test_a_joint_speed_limit_must_be_positive_and_finite(bad: float):
    # Pydantic's message names the entry and the bound it broke (> 0, ≤ 20, finite).
    with pytest.raises(ValidationError, match=r"max_joint_speed\.1\n  Input should be"):
        SlaveConfig(max_joint_speed=(SPEEDS[0], bad, *SPEEDS[2:]))


@pytest.mark.parametrize(
    "R",
    [
        (0.0,) * 9,  # the reviewer's case
        (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0),  # a reflection (det −1)
        (2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),  # not orthonormal
        (math.nan, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
    ],
)
def test_the_slave_from_master_rotation_must_be_one(R):
    with pytest.raises(ValidationError, match="rotation_slave_from_master") as err:
        SlaveConfig(rotation_slave_from_master=R)
    assert "not a rotation matrix; valid: 9 numbers, row-major" in str(err.value)


def test_a_turned_rotation_is_accepted():
    c, s = math.cos(0.3), math.sin(0.3)
    cfg = SlaveConfig(rotation_slave_from_master=(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0))
    assert cfg.rotation_slave_from_master[1] == -s


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e300])
def test_the_predefined_line_must_lie_in_the_workspace(bad: float):
    with pytest.raises(ValidationError, match=r"initial_line_origin_m\.2"):
        EngineNodeConfig(initial_line_origin_m=(0.0, 0.0, bad))
