"""Shared fixtures of the simulator tests: the built-in default scenario and variants."""

from __future__ import annotations

from typing import Any

import pytest

from hal.mujoco import Scenario, load_scenario, parse_scenario


@pytest.fixture(scope="session")
def default_scenario() -> Scenario:
    return load_scenario("default")


@pytest.fixture(scope="session")
def static_scenario(default_scenario: Scenario) -> Scenario:
    """The default scenario with a motionless phantom."""
    return default_scenario.model_copy(update={"phantom_motion": ()})


def variant(base: Scenario, **updates: Any) -> Scenario:
    """`base` with nested updates, e.g. variant(s, phantom={"friction": 0.0}), re-validated."""
    data = base.model_dump()
    for key, value in updates.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return parse_scenario(data)


@pytest.fixture(scope="session")
def make_variant() -> Any:
    return variant
