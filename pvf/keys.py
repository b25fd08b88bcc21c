"""Every Zenoh key expression of the project, in one place (SPEC §1).

Device keys follow the dVRK CRTK contract under an optional namespace::

    keys = Keys(namespace="lab1", mtm_name="MTMR", psm_name="PSM1")
    keys.mtm.measured_js          # "lab1/MTMR/measured_js"
    keys.psm.servo_jp             # "lab1/PSM1/servo_jp"
    keys.footpedals.coag          # "lab1/footpedals/coag"
    keys.pvf.vf_command           # "lab1/pvf/vf/command"
    keys.alive("vf_engine")       # "lab1/pvf/alive/vf_engine"

With an empty namespace the keys are exactly the ROS 2 topic names without the leading
slash, i.e. what ``zenoh-bridge-ros2dds`` publishes for a real dVRK.
This module is pure (no zenoh import): key strings only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final

MTM_NAMES: Final = ("MTMR", "MTML")
PSM_NAMES: Final = ("PSM1", "PSM2", "PSM3")

# One key chunk: no wildcards (*, **), no $ ? # (reserved), no @ admin/verbatim chunks.
_CHUNK: Final = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


class InvalidKeyError(ValueError):
    """A namespace, arm or service name cannot be part of a concrete key expression."""


def validate_namespace(namespace: str) -> str:
    """Return ``namespace`` if it is empty or ``chunk(/chunk)*`` of plain chunks, else raise."""
    if not isinstance(namespace, str):
        raise InvalidKeyError(f"namespace must be a string, got {type(namespace).__name__}")
    if namespace == "":
        return namespace
    for chunk in namespace.split("/"):
        if not _CHUNK.fullmatch(chunk):
            raise InvalidKeyError(
                f"namespace {namespace!r}: chunk {chunk!r} is invalid; valid: '' or chunks of "
                "[A-Za-z0-9_.-] (not starting with . or -) joined by '/', no leading/trailing "
                "slash, no wildcards"
            )
    return namespace


def validate_chunk(name: str, what: str) -> str:
    """Return ``name`` if it is one plain key chunk (e.g. a service name), else raise."""
    if not isinstance(name, str) or not _CHUNK.fullmatch(name):
        raise InvalidKeyError(f"{what} {name!r} is invalid; valid: one chunk of [A-Za-z0-9_.-]")
    return name


def _join(prefix: str, *parts: str) -> str:
    return "/".join(p for p in (prefix, *parts) if p)


@dataclass(frozen=True)
class MtmKeys:
    """CRTK keys of one MTM (``<ns>/<MTM>/...``)."""

    prefix: str

    @property
    def measured_js(self) -> str:
        return f"{self.prefix}/measured_js"

    @property
    def measured_cp(self) -> str:
        return f"{self.prefix}/measured_cp"

    @property
    def measured_cv(self) -> str:
        return f"{self.prefix}/measured_cv"

    @property
    def servo_jf(self) -> str:
        return f"{self.prefix}/servo_jf"

    @property
    def body_servo_cf(self) -> str:
        return f"{self.prefix}/body/servo_cf"

    @property
    def operating_state(self) -> str:
        return f"{self.prefix}/operating_state"

    @property
    def hold(self) -> str:
        return f"{self.prefix}/hold"


@dataclass(frozen=True)
class PsmKeys:
    """CRTK keys of one PSM (``<ns>/<PSM>/...``)."""

    prefix: str

    @property
    def measured_js(self) -> str:
        return f"{self.prefix}/measured_js"

    @property
    def measured_cp(self) -> str:
        return f"{self.prefix}/measured_cp"

    @property
    def servo_jp(self) -> str:
        return f"{self.prefix}/servo_jp"

    @property
    def servo_cp(self) -> str:
        return f"{self.prefix}/servo_cp"

    @property
    def operating_state(self) -> str:
        return f"{self.prefix}/operating_state"

    @property
    def hold(self) -> str:
        return f"{self.prefix}/hold"


@dataclass(frozen=True)
class FootpedalKeys:
    """dVRK foot pedals (``sensor_msgs/Joy``, buttons[0]) and console keys."""

    namespace: str

    @property
    def coag(self) -> str:
        return _join(self.namespace, "footpedals/coag")

    @property
    def clutch(self) -> str:
        return _join(self.namespace, "footpedals/clutch")

    @property
    def operator_present(self) -> str:
        return _join(self.namespace, "console/operator_present")


@dataclass(frozen=True)
class SensorKeys:
    """The trocar force sensor (``geometry_msgs/WrenchStamped``), as a force sensor driver
    publishes it next to the dVRK."""

    namespace: str

    @property
    def measured_cf(self) -> str:
        return _join(self.namespace, "trocar/measured_cf")


@dataclass(frozen=True)
class PvfKeys:
    """The project's own topics (``<ns>/pvf/...``); schemas live with their owners."""

    namespace: str

    def _key(self, *parts: str) -> str:
        return _join(self.namespace, "pvf", *parts)

    @property
    def vf_command(self) -> str:
        """VF engine → master: x_d, K_vf, D_vf."""
        return self._key("vf", "command")

    @property
    def vf_state(self) -> str:
        """VF engine state: mode, fixture, tank, stiffness."""
        return self._key("vf", "state")

    @property
    def master_state(self) -> str:
        """Master → VF engine: x, ẋ, f̂_h, f_vf actually applied (1 kHz)."""
        return self._key("master", "state")

    @property
    def slave_state(self) -> str:
        """Slave → VF engine: tool-tip pose in the patient frame."""
        return self._key("slave", "state")

    @property
    def trocar_state(self) -> str:
        """Trocar sensor → VF engine: filtered force f_s and contact flag."""
        return self._key("trocar", "state")

    @property
    def vf_fixture(self) -> str:
        """VF engine: each new fixture's geometry and its interaction points."""
        return self._key("vf", "fixture")

    @property
    def trocar_tare(self) -> str:
        """Command to the trocar service: tare now."""
        return self._key("trocar", "tare")

    @property
    def mode(self) -> str:
        return self._key("mode")

    @property
    def telemetry(self) -> str:
        return self._key("telemetry")

    @property
    def sim_truth(self) -> str:
        return self._key("sim", "truth")

    @property
    def sim_tick(self) -> str:
        """Lockstep clock tick from the simulator."""
        return self._key("sim", "tick")


@dataclass(frozen=True)
class Keys:
    """All key expressions under one ``namespace`` for one MTM and one PSM."""

    namespace: str = ""
    mtm_name: str = "MTMR"
    psm_name: str = "PSM1"

    def __post_init__(self) -> None:
        validate_namespace(self.namespace)
        self.mtm_named(self.mtm_name)
        self.psm_named(self.psm_name)

    @property
    def mtm(self) -> MtmKeys:
        return self.mtm_named(self.mtm_name)

    @property
    def psm(self) -> PsmKeys:
        return self.psm_named(self.psm_name)

    def mtm_named(self, name: str) -> MtmKeys:
        """Keys of another MTM under the same namespace (bimanual setups)."""
        if name not in MTM_NAMES:
            raise InvalidKeyError(f"MTM name {name!r}; valid: {', '.join(MTM_NAMES)}")
        return MtmKeys(_join(self.namespace, name))

    def psm_named(self, name: str) -> PsmKeys:
        """Keys of another PSM under the same namespace."""
        if name not in PSM_NAMES:
            raise InvalidKeyError(f"PSM name {name!r}; valid: {', '.join(PSM_NAMES)}")
        return PsmKeys(_join(self.namespace, name))

    @property
    def footpedals(self) -> FootpedalKeys:
        return FootpedalKeys(self.namespace)

    @property
    def pvf(self) -> PvfKeys:
        return PvfKeys(self.namespace)

    @property
    def trocar(self) -> SensorKeys:
        return SensorKeys(self.namespace)

    def alive(self, service: str) -> str:
        """Liveliness token key of a service: ``<ns>/pvf/alive/<service>``."""
        return _join(self.namespace, "pvf", "alive", validate_chunk(service, "service"))

    @property
    def alive_all(self) -> str:
        """Selector matching every service's liveliness token."""
        return _join(self.namespace, "pvf", "alive", "*")

    def all_topics(self) -> dict[str, str]:
        """Every concrete data key (no liveliness keys), by a dotted name, for docs and checks."""
        groups: dict[str, object] = {
            "mtm": self.mtm,
            "psm": self.psm,
            "footpedals": self.footpedals,
            "pvf": self.pvf,
            "trocar": self.trocar,
        }
        out: dict[str, str] = {}
        for group, obj in groups.items():
            for attr in dir(type(obj)):
                if isinstance(getattr(type(obj), attr, None), property):
                    out[f"{group}.{attr}"] = getattr(obj, attr)
        return out
