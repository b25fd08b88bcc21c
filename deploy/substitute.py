"""``${VAR}`` substitution in a compose file, from its ``vars:`` and the command line.

Grammar (a subset of docker compose's, so it reads the same):

- ``${NAME}``: the value of NAME;
- ``${NAME:-default}``: NAME if it is non-empty, else ``default`` (literal text);
- ``${NAME:+alt}``: ``alt`` (literal text) if NAME is non-empty, else nothing;
- ``$$``: a literal ``$``.

Every NAME must be declared under ``vars:`` (a typo is an error, not an empty string).
In a list, an item that is empty after substitution is dropped, so an optional argument
is written as two items: ``"${DURATION:+--duration}", "${DURATION}"``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

_NAME = re.compile(r"[A-Z_][A-Z0-9_]*")
_REF = re.compile(r"\$\$|\$\{(?P<name>[^}:]*)(?:(?P<op>:-|:\+)(?P<arg>[^}]*))?\}|\$\{")


class SubstitutionError(ValueError):
    """A ``${...}`` reference that cannot be resolved; the message names the field."""


def where(path: tuple[str | int, ...]) -> str:
    """A field path as pydantic prints it: ``services.sim.command.3``."""
    return ".".join(str(p) for p in path) or "<root>"


def substitute_text(text: str, values: Mapping[str, str], path: tuple[str | int, ...]) -> str:
    """Resolve every reference in ``text``; raise :class:`SubstitutionError` naming ``path``."""

    def one(m: re.Match[str]) -> str:
        if m.group(0) == "$$":
            return "$"
        name = m.group("name")
        if name is None:
            raise SubstitutionError(
                f"{where(path)}: unterminated or empty '${{' in {text!r}; "
                "valid: ${NAME}, ${NAME:-default}, ${NAME:+alt}, $$"
            )
        if not _NAME.fullmatch(name):
            raise SubstitutionError(
                f"{where(path)}: {name!r} in {text!r} is not a variable name; "
                "valid: upper case letters, digits and _ (e.g. PORT)"
            )
        if name not in values:
            raise SubstitutionError(
                f"{where(path)}: variable {name} is not declared; declared: "
                f"{', '.join(sorted(values)) or 'none'} (add it under vars:)"
            )
        value, op, arg = values[name], m.group("op"), m.group("arg") or ""
        if op == ":-":
            return value or arg
        if op == ":+":
            return arg if value else ""
        return value

    return _REF.sub(one, text)


def substitute_tree(node: Any, values: Mapping[str, str], path: tuple[str | int, ...] = ()) -> Any:
    """Substitute in every string of a parsed YAML tree (keys are left alone)."""
    if isinstance(node, str):
        return substitute_text(node, values, path)
    if isinstance(node, dict):
        return {k: substitute_tree(v, values, (*path, str(k))) for k, v in node.items()}
    if isinstance(node, list):
        out = []
        for i, item in enumerate(node):
            new = substitute_tree(item, values, (*path, i))
            if isinstance(item, str) and item and new == "":
                continue  # an optional argument that is unset
            out.append(new)
        return out
    return node


def resolve_vars(declared: Mapping[str, Any], overrides: Mapping[str, str]) -> dict[str, str]:
    """The variables' values: ``overrides`` (the command line) win over the declared
    defaults; a default may use variables declared above it."""
    for name in declared:
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            raise SubstitutionError(
                f"vars.{name}: not a variable name; valid: upper case letters, digits and _"
            )
    unknown = sorted(set(overrides) - set(declared))
    if unknown:
        raise SubstitutionError(
            f"unknown variable(s) {', '.join(unknown)} given on the command line; "
            f"declared in vars: {', '.join(declared) or 'none'}"
        )
    values: dict[str, str] = {}
    for name, default in declared.items():
        if name in overrides:
            values[name] = overrides[name]
            continue
        if default is None:
            default = ""
        if not isinstance(default, str | int | float) or isinstance(default, bool):
            raise SubstitutionError(
                f"vars.{name}: must be a string or a number, got {type(default).__name__}"
            )
        try:  # a default may use the variables above it (overrides already applied)
            values[name] = substitute_text(str(default), values, ("vars", name))
        except SubstitutionError as exc:
            raise SubstitutionError(f"{exc} (a default may use only the vars above it)") from None
    return values
