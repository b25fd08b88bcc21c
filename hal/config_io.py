"""Reading typed configuration files: one YAML dialect and one error format for all of them.

Robot descriptions, scenarios and service configs are all validated by pydantic; an error
names the file, the field path (``joints[2].qmin``), what is wrong and what was given.
"""

from __future__ import annotations

import re
from typing import Any

import yaml
from pydantic import ValidationError


class YamlLoader(yaml.SafeLoader):
    """SafeLoader that also reads 1e-7 and 1.5e3 as floats (YAML 1.2), not as strings."""


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9]+(?:\.[0-9]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load_yaml(text: str) -> Any:
    """Parse YAML text with :class:`YamlLoader`."""
    return yaml.load(text, Loader=YamlLoader)


def format_validation_errors(title: str, err: ValidationError) -> str:
    """``title:`` then one line per error: ``field.path: message (got value)``."""
    lines = [f"{title}:"]
    for e in err.errors():
        loc = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in e["loc"]).lstrip(".")
        msg = e["msg"].removeprefix("Value error, ")
        line = f"  {loc}: {msg}" if loc else f"  {msg}"
        if e["type"] != "missing" and loc and not isinstance(e.get("input"), dict | list):
            got = repr(e.get("input"))
            line += f" (got {got if len(got) <= 80 else got[:77] + '...'})"
        lines.append(line)
    return "\n".join(lines)
