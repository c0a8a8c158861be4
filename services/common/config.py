"""Parameter validation and loading shared by every service.

Each module that owns parameters defines a frozen dataclass (``AdmittanceConfig``, ``DDParams`` ...)
whose ``__post_init__`` calls the ``require_*`` helpers below, so an impossible value is rejected
the moment it is built, with a message naming the parameter.  ``load_sections`` builds such
dataclasses from a TOML file plus ``section.field=value`` overrides (the command-line ``--set``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any, Mapping


class ConfigError(ValueError):
    """An impossible or unknown parameter; the message names it."""

    def __init__(self, parameter: str, message: str):
        super().__init__(f"{parameter}: {message}")
        self.parameter = parameter


def require_finite(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(name, f"must be a finite number, got {value!r}")


def require_positive(name: str, value: float) -> None:
    require_finite(name, value)
    if value <= 0:
        raise ConfigError(name, f"must be > 0, got {value!r}")


def require_non_negative(name: str, value: float) -> None:
    require_finite(name, value)
    if value < 0:
        raise ConfigError(name, f"must be >= 0, got {value!r}")


def require_range(name: str, value: float, low: float, high: float) -> None:
    require_finite(name, value)
    if not (low <= value <= high):
        raise ConfigError(name, f"must be in [{low}, {high}], got {value!r}")


def require_int(name: str, value, low: int | None = None, high: int | None = None) -> None:
    """An int (not a bool, which Python counts as one), within ``[low, high]`` where given."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(name, f"must be an integer, got {value!r}")
    if low is not None and value < low or high is not None and value > high:
        bounds = f"in [{low}, {high}]" if low is not None and high is not None else \
            (f">= {low}" if low is not None else f"<= {high}")
        raise ConfigError(name, f"must be an integer {bounds}, got {value!r}")


def require_choice(name: str, value: Any, choices) -> None:
    if value not in choices:
        raise ConfigError(name, f"must be one of {sorted(choices)}, got {value!r}")


def parse_override(text: str) -> tuple[str, Any]:
    """``'dd.mu=20'`` -> ``('dd.mu', 20)``; the value is parsed as a TOML value, else kept a string."""
    if "=" not in text:
        raise ConfigError(text, "an override must look like section.field=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value


def _set_nested(tree: dict, dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(dotted, f"'{part}' is not a section")
    node[parts[-1]] = value


# a field's kind, from its default (a file or --set gives TOML values: strings, numbers, bools, lists)
_KINDS = ((bool, "a boolean (true or false)"), (str, "a string"), (int, "an integer"), (float, "a number"),
          (tuple, "a list"))


def _require_kind_of(parameter: str, value, default) -> None:
    """``value`` of the kind of ``default``, or ``ConfigError`` naming the parameter: a wrong type
    in a file or a flag is the user's mistake to be told of, not a TypeError deep in a service."""
    for kind, described in _KINDS:
        if type(default) is kind:
            ok = type(value) is kind or (kind is float and type(value) is int)
            if not ok:
                raise ConfigError(parameter, f"must be {described}, got {value!r}")
            return


def build(cls, values: Mapping[str, Any] | None, section: str):
    """Build dataclass ``cls`` from ``values``; unknown keys are an error naming ``section.key``."""
    values = dict(values or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(values) - set(fields)
    if unknown:
        key = sorted(unknown)[0]
        raise ConfigError(f"{section}.{key}", f"unknown parameter (known: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, value in values.items():
        default = fields[name].default
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, list):
            value = tuple(value)
        _require_kind_of(f"{section}.{name}", value, default)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if exc.parameter.startswith(section + "."):
            raise
        raise ConfigError(f"{section}.{exc.parameter}", str(exc).split(": ", 1)[-1]) from None


def load_tree(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """The raw ``{section: {field: value}}`` tree from a TOML file with overrides applied."""
    tree: dict = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(str(path), "config file not found")
        try:
            tree = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(str(path), f"not valid TOML: {exc}") from None
    for text in overrides:
        key, value = parse_override(text)
        _set_nested(tree, key, value)
    return tree


def to_dict(obj) -> dict:
    """A dataclass config as plain data (tuples as lists), for metrics.json and recordings."""
    from .plain import plain

    return plain(obj)
