"""Value checks of the scenario loader: each returns the checked value or raises a
:class:`comms.config.ConfigError` naming the full key path (``vehicles[2].start.u``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from comms.config import ConfigError

Point = tuple[float, float, float]


def describe(value: Any) -> str:
    """How an error message names a value of the wrong kind."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)}"
    return f"{type(value).__name__} {value!r}"


def number(
    value: Any,
    key: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> float:
    """A finite number (bool is not one) within [lo, hi] (or (lo, hi] with ``lo_open``)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(key, f"expected a number, got {describe(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(key, f"expected a finite number, got {value}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ConfigError(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
    if hi is not None and value > hi:
        raise ConfigError(key, f"must be <= {hi:g}, got {value:g}")
    return value


def positive(value: Any, key: str) -> float:
    return number(value, key, lo=0.0, lo_open=True)


def integer(value: Any, key: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(key, f"expected an integer, got {describe(value)}")
    if not lo <= value <= hi:
        raise ConfigError(key, f"must be in {lo}..{hi}, got {value}")
    return value


def sequence(value: Any, key: str) -> list[Any]:
    if not isinstance(value, list | tuple):
        raise ConfigError(key, f"expected a list, got {describe(value)}")
    return list(value)


def vector(value: Any, key: str, n: int) -> tuple[float, ...]:
    items = sequence(value, key)
    if len(items) != n:
        raise ConfigError(key, f"expected {n} numbers, got {len(items)}")
    return tuple(number(x, f"{key}[{k}]") for k, x in enumerate(items))


def point(value: Any, key: str) -> Point:
    x, y, z = vector(value, key, 3)
    return (x, y, z)


def section(
    data: Mapping[str, Any], name: str, key: str, allowed: Iterable[str]
) -> dict[str, Any]:
    """``data[name]`` as a mapping ({} when absent) whose keys are all in ``allowed``."""
    return mapping(data.get(name, {}), key, allowed)


def mapping(
    value: Any, key: str, allowed: Iterable[str], prefix: str | None = None
) -> dict[str, Any]:
    """``value`` as a mapping whose keys are all in ``allowed``; children are named
    ``prefix.name`` (``prefix`` defaults to ``key``; '' for the top level)."""
    if not isinstance(value, Mapping):
        raise ConfigError(key, f"expected a mapping, got {describe(value)}")
    allowed = tuple(allowed)
    prefix = key if prefix is None else prefix
    for name in value:
        if name not in allowed:
            where = f"{prefix}.{name}" if prefix else str(name)
            raise ConfigError(where, f"unknown key (allowed: {', '.join(allowed)})")
    return dict(value)


Check = Callable[[Any, str], Any]


def fields(cls: type, given: Mapping[str, Any], key: str, checks: Mapping[str, Check],
           defaults: Any = None) -> Any:
    """``cls(**values)``: each key present in ``given`` checked by ``checks[name](value,
    full_key)``, each absent one taken from ``defaults`` (default: ``cls()``)."""
    defaults = cls() if defaults is None else defaults
    values = {
        name: checks[name](given[name], f"{key}.{name}") if name in given
        else getattr(defaults, name)
        for name in cls.__dataclass_fields__
    }  # fmt: skip
    return cls(**values)
