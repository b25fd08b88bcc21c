"""The compose file, typed: services, commands, readiness, restart policy, start order.

Load it with :func:`load_compose`; every error names the field it is about, e.g.
``deploy/compose.yaml: services.master.restart.policy: Input should be 'no', 'on-failure'
or 'always' (got 'sometimes')``.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, Self

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from deploy.substitute import SubstitutionError, resolve_vars, substitute_tree
from pvf.config_errors import describe
from pvf.keys import Keys, validate_chunk, validate_namespace
from pvf.zenoh_session import ZenohSettings, parse_endpoint

DEFAULT_COMPOSE = Path(__file__).with_name("compose.yaml")


class ComposeError(ValueError):
    """The compose file is unreadable or invalid; the message names the file and field."""


class FieldError(ValueError):
    """A validation error about a field below the validated one (``loc`` is relative)."""

    def __init__(self, loc: tuple[str, ...], message: str):
        super().__init__(message)
        self.loc = loc


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class RestartPolicy(_Strict):
    """When a service that exited is started again, how often, and how long after.

    ``no``: never; ``on-failure``: after a failure (a non-zero exit, or any exit of a
    service not ``one_shot``); ``always``: after any exit.
    The k-th restart waits ``min(backoff_max_s, backoff_s * backoff_factor**(k-1))`` [s].
    """

    policy: Literal["no", "on-failure", "always"] = "no"
    max_restarts: int = Field(3, ge=0, le=1000)
    backoff_s: float = Field(0.5, ge=0.0, le=300.0)
    backoff_factor: float = Field(2.0, ge=1.0, le=10.0)
    backoff_max_s: float = Field(10.0, ge=0.0, le=600.0)

    @field_validator("policy", mode="before")
    @classmethod
    def _yaml_no(cls, value: object) -> object:
        # YAML 1.1 reads a bare `no` as false; that is what the writer meant.
        return "no" if value is False else value

    def restarts_after(self, failed: bool) -> bool:
        """Whether the policy restarts a service that exited, ``failed`` or not."""
        return self.policy == "always" or (self.policy == "on-failure" and failed)

    def delay_s(self, restart: int) -> float:
        """Wait in [s] before restart number ``restart`` (1-based)."""
        delay = self.backoff_s
        for _ in range(restart - 1):  # (a power overflowed past the cap: review finding)
            delay *= self.backoff_factor
            if delay >= self.backoff_max_s:
                break
        return min(self.backoff_max_s, delay)


class Readiness(_Strict):
    """When a started service counts as up: its liveliness token is live, or its TCP
    endpoint accepts connections (for a router such as ``zenohd``). Exactly one."""

    liveliness: str | None = None  # service name in the token <ns>/pvf/alive/<name>
    tcp: str | None = None  # e.g. tcp/127.0.0.1:7447
    timeout_s: float = Field(30.0, gt=0.0, le=600.0)

    @field_validator("liveliness")
    @classmethod
    def _token_name(cls, value: str | None) -> str | None:
        return None if value is None else validate_chunk(value, "liveliness service name")

    @field_validator("tcp")
    @classmethod
    def _tcp_endpoint(cls, value: str | None) -> str | None:
        if value is None:
            return None
        ep = parse_endpoint(value)
        if ep.protocol != "tcp":
            raise ValueError(f"{value!r}: readiness probes tcp/<host>:<port> endpoints only")
        if not ep.is_loopback:
            # The supervisor starts processes on its own host: what it waits for listens
            # there (review finding: a remote host was probed, against loopback-only).
            raise ValueError(
                f"{value!r}: a readiness probe is on this host; valid: a loopback host "
                "(127.0.0.1, ::1, localhost)"
            )
        return value

    @model_validator(mode="after")
    def _exactly_one(self) -> Self:
        if (self.liveliness is None) == (self.tcp is None):
            raise ValueError("give exactly one of liveliness (a service name) or tcp (endpoint)")
        return self

    def describe(self, keys: Keys) -> str:
        """What is awaited, for messages: ``liveliness pvf/alive/sim``."""
        if self.liveliness is not None:
            return f"liveliness {keys.alive(self.liveliness)}"
        return f"tcp {self.tcp}"


class ServiceSpec(_Strict):
    """One process: a ``pvf`` verb with its arguments (``command``) or any program."""

    command: tuple[str, ...] | None = None  # pvf verb and args, run with this venv's python
    program: tuple[str, ...] | None = None  # any executable and args (e.g. zenohd)
    depends_on: tuple[str, ...] = ()  # started once these are ready
    ready: Readiness | None = None  # None: ready as soon as it is started
    restart: RestartPolicy = RestartPolicy()
    required: bool = True  # its failure stops everything and fails the run
    # Meant to exit (a one-off step): exit 0 is its success. Otherwise a service that
    # exits has failed, whatever its code: the pvf verbs exit 0 on SIGTERM, and a stray
    # `kill` of the master left the run going on without one (review finding).
    one_shot: bool = False
    env: dict[str, str] = Field(default_factory=dict)
    stop_grace_s: float = Field(5.0, gt=0.0, le=120.0)  # SIGTERM → SIGKILL

    @field_validator("restart", mode="before")
    @classmethod
    def _short_restart(cls, value: object) -> object:
        # `restart: on-failure` is short for `restart: {policy: on-failure}`.
        return {"policy": value} if isinstance(value, str | bool) else value

    @field_validator("command")
    @classmethod
    def _pvf_verb(cls, value: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if value is None:
            return None
        verbs = pvf_verbs()
        if not value or value[0] not in verbs:
            got = value[0] if value else "nothing"
            raise ValueError(f"{got!r} is not a pvf verb; valid: {', '.join(sorted(verbs))}")
        return value

    @field_validator("program")
    @classmethod
    def _program(cls, value: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if value is not None and (not value or not value[0]):
            raise ValueError("needs an executable as its first item")
        return value

    @model_validator(mode="after")
    def _one_command(self) -> Self:
        if (self.command is None) == (self.program is None):
            raise ValueError("give exactly one of command (a pvf verb) or program")
        return self


class ZenohWatch(_Strict):
    """Where the supervisor opens its client session to watch the liveliness tokens."""

    connect: tuple[str, ...] = Field(min_length=1)

    @field_validator("connect")
    @classmethod
    def _endpoints(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        for text in value:
            parse_endpoint(text)
        try:  # what the watch's client session will be given (e.g. no 0.0.0.0 to connect to)
            ZenohSettings(mode="client", connect=value)
        except ValidationError as exc:
            raise ValueError("; ".join(e["msg"] for e in exc.errors())) from None
        return value


class ComposeConfig(_Strict):
    """A whole deployment: variables already substituted."""

    version: Literal[1] = 1
    vars: dict[str, str] = Field(default_factory=dict)  # resolved values, for messages
    namespace: str = ""  # key namespace, given to every service as $PVF_NAMESPACE
    zenoh: ZenohWatch
    env: dict[str, str] = Field(default_factory=dict)  # for every service
    services: dict[str, ServiceSpec] = Field(min_length=1)

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, value: str) -> str:
        return validate_namespace(value)

    @field_validator("services")
    @classmethod
    def _graph(cls, value: dict[str, ServiceSpec]) -> dict[str, ServiceSpec]:
        for name, spec in value.items():
            try:
                validate_chunk(name, "service name")
            except ValueError as exc:
                raise FieldError((name,), str(exc)) from None
            unknown = [d for d in spec.depends_on if d not in value]
            if unknown:
                raise FieldError(
                    (name, "depends_on"),
                    f"unknown service(s) {', '.join(unknown)}; valid: {', '.join(value)}",
                )
        _levels(value)  # raises on a cycle
        return value

    @property
    def keys(self) -> Keys:
        return Keys(namespace=self.namespace)

    def start_order(self) -> list[str]:
        """Services in start order: dependencies first, file order among equals."""
        return [name for level in _levels(self.services) for name in level]

    def stop_levels(self) -> list[list[str]]:
        """Groups to stop one after the other: dependents before what they depend on."""
        return list(reversed(_levels(self.services)))


def _levels(services: Mapping[str, ServiceSpec]) -> list[list[str]]:
    depth: dict[str, int] = {}

    def visit(name: str, trail: tuple[str, ...]) -> int:
        if name in trail:
            raise ValueError(f"depends_on has a cycle: {' -> '.join((*trail, name))}")
        if name not in depth:
            deps = services[name].depends_on
            depth[name] = 1 + max((visit(d, (*trail, name)) for d in deps), default=-1)
        return depth[name]

    for name in services:
        visit(name, ())
    levels: list[list[str]] = [[] for _ in range(max(depth.values(), default=-1) + 1)]
    for name in services:
        levels[depth[name]].append(name)
    return levels


@functools.cache
def pvf_verbs() -> frozenset[str]:
    """The verbs ``pvf`` has (from the CLI app itself, so the list never goes stale),
    except ``up``: a compose file that starts a compose would only recurse."""
    from typer.main import get_command_name

    from pvf.cli.main import app

    names = {
        c.name or get_command_name(c.callback.__name__)
        for c in app.registered_commands
        if c.callback is not None
    }
    return frozenset(names - {"up"})


def declared_vars(path: Path | None = None) -> frozenset[str]:
    """The variables a compose file declares (its ``vars:``); none if it cannot be read
    (:func:`load_compose` then says why)."""
    try:
        raw = yaml.safe_load((DEFAULT_COMPOSE if path is None else path).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return frozenset()
    declared = raw.get("vars") if isinstance(raw, dict) else None
    return frozenset(declared) if isinstance(declared, dict) else frozenset()


def load_compose(
    path: Path | None = None,
    values: Mapping[str, str] | None = None,
    defaults: Mapping[str, str] | None = None,
) -> ComposeConfig:
    """Read, substitute and validate a compose file (default: ``deploy/compose.yaml``).
    ``values`` override its ``vars`` (an undeclared one is an error); ``defaults`` do
    so only for the variables it declares, under ``values`` (``pvf up``'s environment).

    Raises:
        ComposeError: naming the file and the field, e.g. ``services.sim.ready.timeout_s``.
    """
    path = DEFAULT_COMPOSE if path is None else path
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ComposeError(f"cannot read compose file {path}: {exc}") from None
    if not isinstance(raw, dict):
        raise ComposeError(f"{path}: expected a mapping at the top, got {type(raw).__name__}")
    declared = raw.get("vars")
    soft = {
        k: v for k, v in (defaults or {}).items() if isinstance(declared, dict) and k in declared
    }
    return parse_compose(raw, {**soft, **(values or {})}, source=str(path))


def parse_compose(
    raw: Mapping[str, Any], values: Mapping[str, str], source: str = "<compose>"
) -> ComposeConfig:
    """Validate an already parsed compose tree; ``values`` override its ``vars``."""
    declared = raw.get("vars") or {}
    if not isinstance(declared, dict):
        raise ComposeError(f"{source}: vars: expected a mapping of NAME: default")
    try:
        resolved = resolve_vars(declared, values)
        tree = substitute_tree({k: v for k, v in raw.items() if k != "vars"}, resolved)
    except SubstitutionError as exc:
        raise ComposeError(f"{source}: {exc}") from None
    try:
        return ComposeConfig.model_validate({**tree, "vars": resolved})
    except ValidationError as exc:
        raise ComposeError(f"{source}: {format_errors(exc)}") from None


def format_errors(exc: ValidationError) -> str:
    """Each error as ``field.path: message (got value; valid: range)``, joined by ``; ``
    (the path goes on into a field whose validator names a part of it: FieldError)."""
    inner = []
    for e in exc.errors():
        err = (e.get("ctx") or {}).get("error")
        inner.append(err.loc if isinstance(err, FieldError) else ())
    return describe(exc, ComposeConfig, inner)
