"""The scenario's ``comms`` section (the simulated inter-vehicle link) and the ConfigError.

Every key is optional; an unknown key or an invalid value raises :class:`ConfigError` naming the
full key (``comms.loss.p: must be in [0, 1], got 1.5``).

Keys (defaults in brackets):

- ``period`` [0.1]: seconds between two broadcasts of each vehicle (> 0). Each vehicle owns one
  TDMA slot of the period (see :class:`comms.link_model.BroadcastSchedule`).
- ``latency`` [0.0]: delay from broadcast to reception, seconds: a number >= 0, or the string
  ``"range"`` for an acoustic modem, latency = range / 1500 m/s + ``airtime``.
- ``airtime`` [0.0]: seconds >= 0 added to the range latency (the packet's transmission time);
  only allowed with ``latency: range`` (a fixed latency already includes it).
- ``max_range`` [null = unlimited]: metres > 0; a packet sent farther than this is not received
  (counted as ``out_of_range``, not as lost).
- ``loss`` [{model: none}]: the packet-loss model of every receiving link, one of
  ``{model: none}``, ``{model: bernoulli, p}`` (each packet lost with probability p), or
  ``{model: gilbert-elliott, p_gb, p_bg, loss_good [0], loss_bad [1]}``: a two-state Markov chain
  advanced once per packet (good -> bad with p_gb, bad -> good with p_bg) that loses a packet
  with probability loss_good in the good state and loss_bad in the bad state (Gilbert 1960,
  Elliott 1963). All probabilities in [0, 1]. Mean loss pi_b loss_bad + pi_g loss_good with
  pi_b = p_gb / (p_gb + p_bg); with loss_bad = 1, loss_good = 0 the mean burst is 1/p_bg packets.
  ``{model: acoustic, ...}`` computes each packet's loss from the physics of the channel (range,
  frequency, noise, fading; see :class:`AcousticConfig` for its keys and defaults and
  :mod:`comms.acoustic`): it also sets the latency (range / sound speed + the frame's airtime),
  so ``latency`` and ``airtime`` must be left out, and it makes the modems half-duplex and frames
  that overlap at a receiver collide.
- ``mac`` [tdma]: how the vehicles share the channel: ``tdma`` (each vehicle broadcasts once per
  period in its own slot; with the acoustic model the slot, period / number of vehicles, must hold
  a frame's airtime + the largest propagation delay (max_range / sound speed) + ``guard``,
  checked when the scenario is loaded) or ``aloha`` (each vehicle broadcasts once per period at a
  uniformly random time inside it, drawn from the seed: frames collide; comms.acoustic.mac).
  Collisions and half-duplex are modelled with the acoustic loss model only (the other models
  have no frames: with them ``aloha`` only changes when the vehicles broadcast).
- ``guard`` [0.02]: seconds >= 0 of TDMA guard time per slot (it must cover the control step,
  since a slot fires at the first step at or after its time).
- ``seed`` [1]: integer >= 0; with the sender and receiver ids it seeds each receiving link, so a
  run is reproducible and the links are independent.
- ``timeout`` [max(5 period, 2.0)]: seconds of silence (no sample received) after which a
  neighbour is dropped from the coordination sum of (3.51); must exceed ``period``.
- ``blackout`` [[] = none]: a list of ``[t0, t1]`` windows of simulated time (0 <= t0 < t1,
  seconds, in increasing order, not overlapping) in which the link is fully lost: every packet
  sent inside one is lost on every link (a fault-injection key; omitted from the resolved
  section when empty).

:meth:`LinkConfig.as_dict` gives the section back with every default filled in;
``parse_comms(cfg.as_dict()) == cfg``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from comms.acoustic.physics import mackenzie_sound_speed

LossModelName = Literal["none", "bernoulli", "gilbert-elliott", "acoustic"]
MacName = Literal["tdma", "aloha"]
MACS = ("tdma", "aloha")
FADINGS = ("none", "rayleigh")
NOMINAL_SOUND_SPEED = 1500.0
"""m/s (Urick 1983: 1450 to 1550 m/s over the ocean; the usual nominal value for modem ranging)."""

RANGE_LATENCY = "range"


class ConfigError(ValueError):
    """A bad scenario or configuration value: ``str(err) == f"{err.key}: {err.problem}"``."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key}: {problem}")
        self.key = key
        self.problem = problem

    def in_file(self, path: object) -> str:
        """The message for a tool that reads file ``path``: prefixed by the path unless the
        error already names that file as its key (a file that cannot be read), so the path is
        printed once."""
        return str(self) if self.key == str(path) else f"{path}: {self}"

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str]]:
        # The default reduce would call ConfigError(message) with one argument.
        return (type(self), (self.key, self.problem))


@dataclass(frozen=True)
class SoundSpeed:
    """``sound_speed``: a number (m/s), or ``{temperature, salinity, depth}`` (deg C, ppt, m) for
    Mackenzie's (1981) equation; ``speed`` is the resolved m/s."""

    speed: float = NOMINAL_SOUND_SPEED
    temperature: float | None = None
    salinity: float | None = None
    depth: float | None = None

    def as_value(self) -> float | dict[str, float]:
        if self.temperature is None:
            return self.speed
        return {"temperature": self.temperature, "salinity": self.salinity,
                "depth": self.depth}


@dataclass(frozen=True)
class AcousticConfig:
    """The acoustic model's keys in ``comms.loss`` (defaults: a 25 kHz mid-range modem).

    frequency_khz [25]: carrier f, kHz; source_level_db [160]: SL, dB re 1 uPa at 1 m;
    bandwidth_khz [5]: receiver band B, kHz; bitrate [1000]: R, bit/s; frame_bits [256]: bits on
    the air per broadcast (the 12-byte packet plus 160 bits of framing and padding); preamble [0]:
    s added to each frame's airtime (synchronisation); spreading [1.5]: k; shipping [0.5]: s in
    [0, 1]; wind [5]: m/s; fading [none]: ``none`` (AWGN) or ``rayleigh``; sound_speed [1500]:
    m/s or {temperature, salinity [35], depth [0]} (Mackenzie 1981); capture_db [null]: with a
    number, of two overlapping frames the one received that many dB above every other survives
    (capture); null: every overlapping frame is lost.
    """

    frequency_khz: float = 25.0
    source_level_db: float = 160.0
    bandwidth_khz: float = 5.0
    bitrate: float = 1000.0
    frame_bits: int = 256
    preamble: float = 0.0
    spreading: float = 1.5
    shipping: float = 0.5
    wind: float = 5.0
    fading: str = "none"
    sound_speed: SoundSpeed = field(default_factory=SoundSpeed)
    capture_db: float | None = None

    @property
    def sound_speed_m_s(self) -> float:
        return self.sound_speed.speed

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"model": "acoustic"}
        out.update((name, getattr(self, name)) for name in _ACOUSTIC_NUMBERS)
        out.update(fading=self.fading, sound_speed=self.sound_speed.as_value(),
                   capture_db=self.capture_db)
        return out


@dataclass(frozen=True)
class LossConfig:
    """Packet-loss model of a receiving link (the ``comms.loss`` mapping)."""

    model: LossModelName = "none"
    p: float = 0.0  # bernoulli
    p_gb: float = 0.0  # gilbert-elliott: good -> bad per packet
    p_bg: float = 1.0  # gilbert-elliott: bad -> good per packet
    loss_good: float = 0.0
    loss_bad: float = 1.0
    acoustic: AcousticConfig | None = None  # model acoustic

    def stationary_bad(self) -> float:
        """pi_b = p_gb / (p_gb + p_bg); 0 when the chain never leaves the good state."""
        total = self.p_gb + self.p_bg
        return self.p_gb / total if total > 0.0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        if self.model == "none":
            return {"model": "none"}
        if self.model == "bernoulli":
            return {"model": "bernoulli", "p": self.p}
        if self.acoustic is not None:
            return self.acoustic.as_dict()
        return {
            "model": "gilbert-elliott",
            "p_gb": self.p_gb,
            "p_bg": self.p_bg,
            "loss_good": self.loss_good,
            "loss_bad": self.loss_bad,
        }


@dataclass(frozen=True)
class LinkConfig:
    """The parsed ``comms`` section (see the module docstring for every key)."""

    period: float = 0.1
    latency: float | Literal["range"] = 0.0
    airtime: float = 0.0
    max_range: float | None = None
    loss: LossConfig = field(default_factory=LossConfig)
    seed: int = 1
    timeout: float = 2.0
    blackout: tuple[tuple[float, float], ...] = ()
    mac: MacName = "tdma"
    guard: float = 0.02

    @property
    def range_latency(self) -> bool:
        return self.latency == RANGE_LATENCY

    def as_dict(self) -> dict[str, Any]:
        """The resolved section, every default filled in (for the run's scenario.yaml)."""
        out: dict[str, Any] = {
            "period": self.period,
            "latency": self.latency,
            "airtime": self.airtime,
            "max_range": self.max_range,
            "loss": self.loss.as_dict(),
            "seed": self.seed,
            "timeout": self.timeout,
        }
        if self.loss.model == "acoustic" or self.mac != "tdma":
            out.update(mac=self.mac, guard=self.guard)
        if self.blackout:
            out["blackout"] = [list(w) for w in self.blackout]
        return out


def default_timeout(period: float) -> float:
    """max(5 period, 2.0) s: five missed broadcasts, and never less than 2 s of silence."""
    return max(5.0 * period, 2.0)


def _number(section: Mapping[str, Any], name: str, key: str, default: float) -> float:
    value = section.get(name, default)
    # bool is an int subclass; `period: yes` is a typo, not 1.0.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(key, f"must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(key, f"must be finite, got {value!r}")
    return value


def _positive(section: Mapping[str, Any], name: str, key: str, default: float) -> float:
    value = _number(section, name, key, default)
    if value <= 0.0:
        raise ConfigError(key, f"must be > 0, got {value:g}")
    return value


def _non_negative(section: Mapping[str, Any], name: str, key: str, default: float) -> float:
    value = _number(section, name, key, default)
    if value < 0.0:
        raise ConfigError(key, f"must be >= 0, got {value:g}")
    return value


def _probability(section: Mapping[str, Any], name: str, key: str, default: float) -> float:
    value = _number(section, name, key, default)
    if not 0.0 <= value <= 1.0:
        raise ConfigError(key, f"must be in [0, 1], got {value:g}")
    return value


def _mapping(value: Any, key: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(key, f"must be a mapping, got {value!r}")
    for name in value:
        if not isinstance(name, str):
            raise ConfigError(key, f"keys must be strings, got {name!r}")
    return value


def _reject_unknown(section: Mapping[str, Any], allowed: tuple[str, ...], prefix: str,
                    context: str = "") -> None:
    for name in section:
        if name not in allowed:
            raise ConfigError(f"{prefix}.{name}",
                              f"unknown key{context} (allowed: {', '.join(allowed)})")


_LOSS_KEYS: dict[str, tuple[str, ...]] = {
    "none": ("model",),
    "bernoulli": ("model", "p"),
    "gilbert-elliott": ("model", "p_gb", "p_bg", "loss_good", "loss_bad"),
    "acoustic": ("model", "frequency_khz", "source_level_db", "bandwidth_khz", "bitrate",
                 "frame_bits", "preamble", "spreading", "shipping", "wind", "fading",
                 "sound_speed", "capture_db"),
}
_ACOUSTIC_NUMBERS = ("frequency_khz", "source_level_db", "bandwidth_khz", "bitrate",
                     "frame_bits", "preamble", "spreading", "shipping", "wind")
_LOSS_REQUIRED: dict[str, tuple[str, ...]] = {
    "none": (),
    "bernoulli": ("p",),
    "gilbert-elliott": ("p_gb", "p_bg"),
    "acoustic": (),
}


def parse_loss(section: Any, prefix: str = "comms.loss") -> LossConfig:
    """Parse the ``loss`` mapping; keys that do not belong to the chosen model are errors."""
    if section is None:
        return LossConfig()
    section = _mapping(section, prefix)
    model = section.get("model", "none")
    if model not in _LOSS_KEYS:
        raise ConfigError(f"{prefix}.model",
                          f"must be one of {', '.join(_LOSS_KEYS)}, got {model!r}")
    _reject_unknown(section, _LOSS_KEYS[model], prefix, f" for model {model}")
    for name in _LOSS_REQUIRED[model]:
        if name not in section:
            raise ConfigError(f"{prefix}.{name}", f"required by model {model}")
    if model == "bernoulli":
        return LossConfig(model="bernoulli", p=_probability(section, "p", f"{prefix}.p", 0.0))
    if model == "gilbert-elliott":
        values = {name: _probability(section, name, f"{prefix}.{name}", getattr(LossConfig, name))
                  for name in _LOSS_KEYS[model][1:]}
        return LossConfig(model="gilbert-elliott", **values)
    if model == "acoustic":
        return LossConfig(model="acoustic", acoustic=parse_acoustic(section, prefix))
    return LossConfig()


def parse_sound_speed(value: Any, key: str) -> SoundSpeed:
    """``sound_speed``: m/s in [1400, 1600], or {temperature, salinity [35], depth [0]}."""
    if isinstance(value, Mapping):
        section = _mapping(value, key)
        _reject_unknown(section, ("temperature", "salinity", "depth"), key)
        if "temperature" not in section:
            raise ConfigError(f"{key}.temperature", "required (deg C) for Mackenzie's equation")
        t = _number(section, "temperature", f"{key}.temperature", 0.0)
        s = _number(section, "salinity", f"{key}.salinity", 35.0)
        d = _non_negative(section, "depth", f"{key}.depth", 0.0)
        if not (-2.0 <= t <= 40.0 and 0.0 <= s <= 45.0 and d <= 12000.0):
            raise ConfigError(key, "outside sea water (temperature -2..40 C, salinity 0..45 ppt,"
                              f" depth 0..12000 m): {t:g}, {s:g}, {d:g}")
        return SoundSpeed(mackenzie_sound_speed(t, s, d), t, s, d)
    c = _number({"c": value}, "c", key, NOMINAL_SOUND_SPEED)
    if not 1400.0 <= c <= 1600.0:
        raise ConfigError(key, f"must be in [1400, 1600] m/s (sea water), got {c:g}")
    return SoundSpeed(c)


def parse_acoustic(section: Mapping[str, Any], prefix: str) -> AcousticConfig:
    """The keys of ``{model: acoustic, ...}`` (see :class:`AcousticConfig`)."""
    d = AcousticConfig()
    values: dict[str, Any] = {}
    for name in ("frequency_khz", "bandwidth_khz", "bitrate", "spreading"):
        values[name] = _positive(section, name, f"{prefix}.{name}", getattr(d, name))
    values["source_level_db"] = _number(section, "source_level_db",
                                        f"{prefix}.source_level_db", d.source_level_db)
    bits = section.get("frame_bits", d.frame_bits)
    if isinstance(bits, bool) or not isinstance(bits, int) or bits < 1:
        raise ConfigError(f"{prefix}.frame_bits", f"must be an integer >= 1, got {bits!r}")
    values["frame_bits"] = bits
    values["preamble"] = _non_negative(section, "preamble", f"{prefix}.preamble", d.preamble)
    values["shipping"] = _probability(section, "shipping", f"{prefix}.shipping", d.shipping)
    values["wind"] = _non_negative(section, "wind", f"{prefix}.wind", d.wind)
    fading = section.get("fading", d.fading)
    if fading not in FADINGS:
        raise ConfigError(f"{prefix}.fading", f"must be one of {', '.join(FADINGS)}, "
                          f"got {fading!r}")
    values["fading"] = fading
    values["sound_speed"] = parse_sound_speed(section.get("sound_speed", NOMINAL_SOUND_SPEED),
                                              f"{prefix}.sound_speed")
    if section.get("capture_db") is not None:
        values["capture_db"] = _non_negative(section, "capture_db", f"{prefix}.capture_db", 0.0)
    return AcousticConfig(**values)


_COMMS_KEYS = ("period", "latency", "airtime", "max_range", "loss", "seed", "timeout", "blackout",
               "mac", "guard")


def parse_blackout(value: Any, key: str) -> tuple[tuple[float, float], ...]:
    """The ``blackout`` list of [t0, t1] windows (see the module docstring)."""
    if value is None:
        return ()
    if not isinstance(value, list | tuple):
        raise ConfigError(key, f"must be a list of [t0, t1] windows, got {value!r}")
    windows: list[tuple[float, float]] = []
    for n, item in enumerate(value):
        where = f"{key}[{n}]"
        if not isinstance(item, list | tuple) or len(item) != 2:
            raise ConfigError(where, f"must be [t0, t1], got {item!r}")
        t0 = _non_negative({"t0": item[0]}, "t0", f"{where}[0]", 0.0)
        t1 = _number({"t1": item[1]}, "t1", f"{where}[1]", 0.0)
        if t1 <= t0:
            raise ConfigError(where, f"needs t0 < t1, got [{t0:g}, {t1:g}]")
        if windows and t0 < windows[-1][1]:
            raise ConfigError(where, f"starts at {t0:g}, before the previous window ends "
                              f"({windows[-1][1]:g}): give the windows in order, apart")
        windows.append((t0, t1))
    return tuple(windows)


def parse_comms(section: Mapping[str, Any] | None, prefix: str = "comms") -> LinkConfig:
    """Parse the scenario's ``comms`` section (None or {} gives every default).

    Raises ConfigError naming the full key (``prefix.name``) for an unknown key or a bad value.
    """
    if section is None:
        section = {}
    section = _mapping(section, prefix)
    _reject_unknown(section, _COMMS_KEYS, prefix)

    period = _positive(section, "period", f"{prefix}.period", 0.1)
    loss = parse_loss(section.get("loss"), f"{prefix}.loss")
    if loss.model == "acoustic":
        for name in ("latency", "airtime"):
            if section.get(name, 0) not in (0, RANGE_LATENCY):
                raise ConfigError(f"{prefix}.{name}", "the acoustic loss model computes the "
                                  "latency (range / sound speed + airtime): leave it out")

    latency_value = section.get("latency", 0.0)
    latency: float | Literal["range"]
    if isinstance(latency_value, str):
        if latency_value != RANGE_LATENCY:
            raise ConfigError(f"{prefix}.latency",
                              f"must be a number >= 0 or \"range\", got {latency_value!r}")
        latency = RANGE_LATENCY
    else:
        latency = _non_negative(section, "latency", f"{prefix}.latency", 0.0)

    airtime = _non_negative(section, "airtime", f"{prefix}.airtime", 0.0)
    if airtime > 0.0 and latency != RANGE_LATENCY:
        raise ConfigError(f"{prefix}.airtime",
                          "only used with latency: range (a fixed latency already includes it)")

    max_range: float | None = None
    if section.get("max_range") is not None:
        max_range = _positive(section, "max_range", f"{prefix}.max_range", 0.0)

    seed = section.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{prefix}.seed", f"must be an integer >= 0, got {seed!r}")

    if section.get("timeout") is None:
        timeout = default_timeout(period)
    else:
        timeout = _positive(section, "timeout", f"{prefix}.timeout", 0.0)
        if timeout <= period:
            # Silence is measured between receptions, which are `period` apart at best.
            raise ConfigError(f"{prefix}.timeout",
                              f"must be greater than period ({period:g} s), got {timeout:g}")

    blackout = parse_blackout(section.get("blackout"), f"{prefix}.blackout")

    mac = section.get("mac", "tdma")
    if mac not in MACS:
        raise ConfigError(f"{prefix}.mac", f"must be one of {', '.join(MACS)}, got {mac!r}")
    guard = _non_negative(section, "guard", f"{prefix}.guard", 0.02)
    if loss.model == "acoustic":
        latency, airtime = RANGE_LATENCY, 0.0

    return LinkConfig(period=period, latency=latency, airtime=airtime, max_range=max_range,
                      loss=loss, seed=seed, timeout=timeout, blackout=blackout, mac=mac,
                      guard=guard)
