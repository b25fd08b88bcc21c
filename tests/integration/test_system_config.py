"""SystemConfig: which scheduler runs the in-process services."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from pvf.system import SystemConfig


def test_auto_is_cooperative_only_for_the_shared_session_lockstep() -> None:
    assert SystemConfig().cooperative
    assert not SystemConfig(transport="sessions").cooperative
    assert not SystemConfig(lockstep=False).cooperative
    assert not SystemConfig(scheduler="threads").cooperative


@pytest.mark.parametrize("update", [{"lockstep": False}, {"transport": "sessions"}])
def test_cooperative_outside_the_shared_session_lockstep_is_refused(update: dict) -> None:
    with pytest.raises(ValidationError, match=r"cooperative.*valid otherwise: 'auto', 'threads'"):
        SystemConfig(scheduler="cooperative", **update)


def test_an_unknown_service_is_refused_with_the_valid_names() -> None:
    with pytest.raises(ValidationError, match=r"unknown services \['sim'\]; valid: master, slave"):
        SystemConfig(services=("master", "sim"))


def test_a_master_saturating_its_spring_later_than_the_engine_budgets_is_refused() -> None:
    # The engine budgets a stiffness rise with the spring energy at its own force cap; a
    # master with a higher cap renders more than the tank was asked to cover.
    from services.master.core import MasterConfig

    with pytest.raises(ValidationError, match=r"master.max_spring_force_n \(12 N\) exceeds"):
        SystemConfig(master=MasterConfig(max_spring_force_n=12.0))
    lower = SystemConfig(master=MasterConfig(max_spring_force_n=6.0))  # conservative: fine
    assert lower.master.max_spring_force_n == 6.0
