"""Read a run's MCAP back into time series (numpy arrays), for metrics and figures."""

from __future__ import annotations

import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from pvf import messages as m
from pvf.keys import Keys

Arr = np.ndarray


@dataclass
class Series:
    """Columns of one topic: ``t_s`` (N,) and one array per field."""

    t_s: Arr
    cols: dict[str, Arr]

    def __getitem__(self, name: str) -> Arr:
        return self.cols[name]

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass
class RunLog:
    """The topics an experiment's figures and metrics need."""

    master: Series
    vf: Series
    trocar: Series
    slave: Series
    truth: Series
    fixtures: list[m.FixtureGeometry] = field(default_factory=list)


_FIELDS: dict[str, tuple[type[m._Msg], tuple[str, ...]]] = {
    "master": (
        m.MasterState,
        ("x_m", "f_h_hat_n", "f_vf_n", "spring_energy_j", "work_j", "stiffness_n_per_m"),
    ),
    "vf": (
        m.VFState,
        (
            "k_n_per_m",
            "k_desired_n_per_m",
            "tank_energy_j",
            "stiffness_held",
            "beta_space",
            "beta_time",
            "n_points",
            "fixture_version",
            "fixture_origin_m",
            "tank_underflows",
        ),
    ),
    "trocar": (m.TrocarState, ("force_n", "norm_n", "contact")),
    "slave": (m.SlaveState, ("tip_m",)),
    "truth": (m.SimTruth, ("psm_tip_m", "hand_force_n", "contact_force_n", "mtm_handle_m")),
}


def read_run(path: Path, keys: Keys | None = None) -> RunLog:
    """Parse the JSON topics of a run log (CDR device topics are left to other tools)."""
    keys = keys or Keys()
    topic_of = {
        "/" + keys.pvf.master_state: "master",
        "/" + keys.pvf.vf_state: "vf",
        "/" + keys.pvf.trocar_state: "trocar",
        "/" + keys.pvf.slave_state: "slave",
        "/" + keys.pvf.sim_truth: "truth",
    }
    rows: dict[str, list[m._Msg]] = {name: [] for name in _FIELDS}
    fixtures: list[m.FixtureGeometry] = []
    fixture_topic = "/" + keys.pvf.vf_fixture
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            name = topic_of.get(channel.topic)
            if name is not None:
                rows[name].append(m.decode(_FIELDS[name][0], message.data))
            elif channel.topic == fixture_topic:
                fixtures.append(m.decode(m.FixtureGeometry, message.data))
    series = {name: _columns(rows[name], _FIELDS[name][0], _FIELDS[name][1]) for name in _FIELDS}
    return RunLog(fixtures=fixtures, **series)


def _columns(msgs: list[m._Msg], model: type[m._Msg], fields: tuple[str, ...]) -> Series:
    msgs = sorted(msgs, key=lambda x: x.t_s)
    t = np.array([x.t_s for x in msgs], dtype=np.float64)
    cols: dict[str, Arr] = {}
    for name in fields:
        values = [getattr(x, name) for x in msgs]
        if _is_vec3(model, name):
            # (N, 3) whatever the values: a field that is None throughout (a pose run's
            # fixture origin without a fixture) or an empty topic is still (N, 3), NaN.
            cols[name] = np.array(
                [v if v is not None else (np.nan,) * 3 for v in values], dtype=np.float64
            ).reshape(len(values), 3)
        else:
            cols[name] = np.array(values, dtype=np.float64)
    return Series(t, cols)


def _is_vec3(model: type[m._Msg], name: str) -> bool:
    """Whether ``model.name`` is a :data:`pvf.messages.Vec3` or :data:`~pvf.messages.Position3`
    (optional or not)."""
    annotation = model.model_fields[name].annotation
    # pydantic unwraps the alias (Annotated) of a plain field, not inside Optional.
    kinds = (m.Vec3, m.Position3)
    return any(
        annotation == typing.get_args(kind)[0] or kind in typing.get_args(annotation)
        for kind in kinds
    )
