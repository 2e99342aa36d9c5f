"""The autopilot's parameter table (MAVLink parameter protocol names, all REAL32).

Each parameter has a default, a valid range and a one-line meaning. ``ParamStore.set``
refuses a value outside its range (or a value that breaks a condition of the paper that
can be checked from this vehicle's own parameters) and says why; the caller keeps the
old value and reports the reason as ``STATUSTEXT``. Conditions that involve several
parameters at once and may be passed through while a GCS sets them one by one (the speed
envelope (3.50), the vehicle's own row of the linkage matrix) are checked at arming.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

from laws.cross_track import CrossTrackGains
from scenario.defaults import BY_PARAM, GAIN_PARAMS, MAX_VEHICLES


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    lo: float
    hi: float
    lo_open: bool
    doc: str

    def check(self, value: float) -> str | None:
        if not math.isfinite(value):
            return f"{self.name}: {value} is not a finite number"
        too_low = value <= self.lo if self.lo_open else value < self.lo
        if too_low or value > self.hi:
            left = "(" if self.lo_open else "["
            return f"{self.name}: {value:g} outside {left}{self.lo:g}, {self.hi:g}]"
        return None


def _p(name: str, default: float, lo: float, hi: float, doc: str,
       lo_open: bool = False) -> ParamDef:
    return ParamDef(name, default, lo, hi, lo_open, doc)


def _tunable(name: str, lo: float, hi: float, lo_open: bool = True) -> ParamDef:
    """A parameter of scenario.defaults.TUNABLES: its default and meaning come from there."""
    t = BY_PARAM[name]
    return ParamDef(name, t.default, lo, hi, lo_open, t.doc)


PARAM_DEFS: tuple[ParamDef, ...] = (
    _p("FORM_DX", 0.0, -1e4, 1e4, "along-track offset D_x of this vehicle in the formation, m"),
    _p("FORM_DY", 0.0, -1e4, 1e4, "cross-track offset D_y (to starboard), m"),
    _p("FORM_DZ", 0.0, -1e4, 1e4, "vertical offset D_z (down), m"),
    _tunable("FORM_UD", 0.0, 10.0),
    _tunable("FORM_A", 0.0, 10.0),
    *(
        _p(f"FORM_G_{i}", 0.0, 0.0, 1e3, f"linkage weight gamma_ji to vehicle {i} (0 = no link)")
        for i in range(1, MAX_VEHICLES + 1)
    ),
    _tunable("CTL_KU", 0.0, 1e3),
    _tunable("CTL_KTHETA", 0.0, 1e3),
    _tunable("CTL_KQ", 0.0, 1e3),
    _tunable("CTL_KPSI", 0.0, 1e3),
    _tunable("CTL_KR", 0.0, 1e3),
    _tunable("LOS_DELTA", 0.0, 1e4),
    _tunable("LOS_GUIDE", 0.0, 1.0, lo_open=False),
    _tunable("LOS_SIGMA_Y", 0.0, 5.0, lo_open=False),
    _tunable("LOS_SIGMA_Z", 0.0, 5.0, lo_open=False),
    _tunable("LOS_TURN_R", 0.0, 1e4, lo_open=False),
    _tunable("VEH_UMIN", 0.0, 10.0),
    _tunable("VEH_UMAX", 0.0, 10.0),
)

WHOLE = {"LOS_GUIDE": "0 (LOS), 1 (ILOS)"}
"""Parameters that take whole values only (a mode switch), with their meaning."""


def cross_track_gains(values: Mapping[str, float]) -> CrossTrackGains:
    """The gains of the cross-track laws from parameter values (CTL_*, LOS_DELTA)."""
    return CrossTrackGains(**{t.symbol: values[t.param] for t in GAIN_PARAMS})


CrossCheck = Callable[[str, float, dict[str, float]], str | None]
"""Extra check on a new value given all current values; returns a reason to refuse."""


class ParamStore:
    """Parameter values by name, in a fixed order (the MAVLink param_index)."""

    def __init__(self, cross_check: CrossCheck | None = None) -> None:
        self._defs = {d.name: d for d in PARAM_DEFS}
        self._order = [d.name for d in PARAM_DEFS]
        self.values: dict[str, float] = {d.name: d.default for d in PARAM_DEFS}
        self._cross_check = cross_check
        self.version = 0  # bumped on every accepted change, so users can cache derived data

    def __len__(self) -> int:
        return len(self._order)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._order)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str | None:
        return self._order[index] if 0 <= index < len(self._order) else None

    def known(self, name: str) -> bool:
        return name in self._defs

    def set(self, name: str, value: float) -> str | None:
        """Set ``name``; return None on success or the reason it was refused."""
        d = self._defs.get(name)
        if d is None:
            return f"{name}: unknown parameter"
        reason = d.check(value)
        if reason is None and name in WHOLE and value != int(value):
            reason = f"{name}: {value:g} is not one of {WHOLE[name]}"
        if reason is None and self._cross_check is not None:
            reason = self._cross_check(name, value, self.values)
        if reason is None:
            self.values[name] = float(value)
            self.version += 1
        return reason

    def gamma_row(self) -> dict[int, float]:
        """The non-zero linkage weights gamma_ji of this vehicle, by neighbour id."""
        row = {}
        for i in range(1, MAX_VEHICLES + 1):
            w = self.values[f"FORM_G_{i}"]
            if w > 0.0:
                row[i] = w
        return row
