"""Keep every test on loopback: a developer's environment must not redirect sessions."""

import pytest


@pytest.fixture(autouse=True)
def _no_zenoh_from_the_environment(monkeypatch):
    for name in ("PVF_ZENOH", "PVF_ZENOH_CONFIG", "PVF_NAMESPACE"):
        monkeypatch.delenv(name, raising=False)
