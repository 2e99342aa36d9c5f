"""Coordination I/O shell: the Zenoh bus, the simulated acoustic channel and the
neighbour estimate, around the pure coordination law (3.51) of
:mod:`autopilot.coordination`.

Per control step: take the samples the channel hands over at this simulated time, update
the neighbour estimate (dead reckoning at u_d; silent neighbours dropped after the
timeout), compute (u_c, u_c_dot) by (3.51), and broadcast this vehicle's xi = x - D_x in
its TDMA slot. The linkage weights gamma_ji come from the ``FORM_G_<i>`` parameters; the
bus subscribes to exactly the neighbours they name.

Without a bus (``--no-zenoh``) or without neighbours, u_c = u_d: each vehicle keeps its
line at the formation speed.

Linkage check before arming (:meth:`Formation.linkage_problem`): an autopilot sees only its own
row of the linkage matrix (its FORM_G_<i>), so each one answers its row on Zenoh
(``formation/<fleet>/<sysid>/gamma``, comms.bus) and, when asked to arm, collects everyone's rows
and checks what Theorem 3.5 needs of the whole matrix (:func:`check_linkage`): every vehicle of
the fleet answered, the matrix is symmetric (gamma_ij = gamma_ji) and its graph connected. The
fleet is the scenario's vehicles (``--comms``), else the vehicles that answer.

Link statistics in telemetry (:meth:`Formation.link_summary`, NAMED_VALUE_FLOAT): ``lnk_sent``,
``lnk_rx``, ``lnk_lost``, ``lnk_late``, ``lnk_age``, ``lnk_nbrs`` (autopilot.telemetry), and
``lnk_rej`` (samples dropped as bad, from the future, with an implausible seq, from outside the
fleet or the linkage, or replayed: comms.channel, autopilot.coordination) and ``lnk_blk``
(samples lost in a ``comms.blackout`` window).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import yaml

from autopilot.coordination import NeighbourEstimator
from autopilot.params import MAX_VEHICLES
from comms.bus import FormationBus
from comms.channel import FormationChannel
from comms.config import ConfigError, LinkConfig, parse_comms
from comms.graph import validate_gamma

Notify = Callable[[str], None]
ROW_QUERY_TIMEOUT = 0.5  # wall s to collect the linkage rows when arming (ms on loopback)
Problem = tuple[str, bool]  # (reason, transient)


def check_linkage(own: int, rows: Mapping[int, Mapping[int, float]],
                  fleet: Sequence[int] | None) -> Problem | None:
    """Whether the linkage matrix the rows make passes Section 3.5 / Theorem 3.5.

    rows[i] = {k: gamma_ik} as vehicle i holds it (rows[own] this vehicle's). fleet: the ids
    that must take part (None: the ids that answered and those this vehicle names). Returns
    (reason, transient) for the first failed condition: a named vehicle outside the fleet, a
    vehicle that has not answered yet (transient: it may be starting), an asymmetric pair (this
    vehicle's first), a disconnected graph; else None.
    """
    own_row = rows[own]
    ids = sorted(fleet) if fleet is not None else sorted(set(rows) | set(own_row) | {own})
    for i in sorted(own_row):
        if i not in ids:
            return f"FORM_G_{i}: vehicle {i} is not in the fleet {ids}", False
    missing = [i for i in ids if i not in rows]
    if missing:
        return (f"no linkage row (FORM_G_*) from vehicle(s) {', '.join(map(str, missing))} "
                "over Zenoh yet", True)
    for i, w in sorted(own_row.items()):
        back = rows[i].get(own, 0.0)
        if back != w:
            return (f"linkage not symmetric: FORM_G_{i} = {w:g} here but vehicle {i} has "
                    f"FORM_G_{own} = {back:g}"), False
    gamma = np.array([[rows[i].get(k, 0.0) for k in ids] for i in ids])
    try:
        validate_gamma(gamma, ids)
    except ValueError as e:
        return str(e), False
    return None


def load_link_config(path: str | None, sysid: int) -> tuple[LinkConfig, list[int]]:
    """The ``comms`` section and the vehicle ids (for the TDMA slots) of a scenario file.

    Every problem (unreadable file, bad YAML, a bad key) is a ConfigError naming it.
    """
    if path is None:
        return parse_comms(None), list(range(1, MAX_VEHICLES + 1))
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except OSError as e:
        raise ConfigError(path, f"cannot read: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise ConfigError(path, f"not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(path, "expected a mapping")
    vehicles = data.get("vehicles", [])
    if not isinstance(vehicles, list):
        raise ConfigError("vehicles", f"expected a list, got {vehicles!r}")
    ids = []
    for n, v in enumerate(vehicles):
        sid = v.get("id") if isinstance(v, dict) else None
        if isinstance(sid, bool) or not isinstance(sid, int) or not 1 <= sid <= MAX_VEHICLES:
            raise ConfigError(f"vehicles[{n}].id", f"expected an integer 1..{MAX_VEHICLES}, "
                              f"got {sid!r}")
        ids.append(sid)
    if sysid not in ids:
        ids.append(sysid)
    return parse_comms(data.get("comms")), sorted(set(ids))


class Formation:
    """Vehicle j's side of the formation: its link to the neighbours and its u_c."""

    def __init__(self, sysid: int, config: LinkConfig, fleet_ids: list[int],
                 bus: FormationBus | None, control_period: float, log: logging.Logger,
                 fleet_known: bool = False) -> None:
        self.sysid = sysid
        self.fleet_ids = list(fleet_ids)
        self.fleet_known = fleet_known  # fleet_ids are the scenario's vehicles, not 1..32
        self.config = config
        self.bus = bus
        self.log = log
        self.notify: Notify = log.info
        self.channel = (
            FormationChannel(config, sysid, fleet_ids, [i for i in fleet_ids if i != sysid], bus,
                             late_tolerance=control_period)
            if bus is not None else None
        )
        self.estimator = NeighbourEstimator({}, config.timeout)
        self.gamma: dict[int, float] = {}
        self.u_d = 0.0
        self.a = 1.0
        self.error = 0.0  # max |xi_j - xi_i_hat| over the live neighbours, m
        self._outgoing: tuple[float, float, tuple[float, float, float]] | None = None

    @classmethod
    @contextmanager
    def open(cls, args: argparse.Namespace, log: logging.Logger,
             control_period: float = 0.01) -> Iterator[Formation]:
        config, ids = load_link_config(args.comms, args.sysid)
        known = args.comms is not None
        if args.no_zenoh:
            yield cls(args.sysid, config, ids, None, control_period, log, known)
            return
        bus = FormationBus(args.fleet, args.sysid, [], listen=args.zenoh_listen,
                           connect=args.zenoh_connect, router=args.zenoh_router)
        with bus:
            yield cls(args.sysid, config, ids, bus, control_period, log, known)

    def configure(self, gamma: dict[int, float], u_d: float, a: float) -> None:
        """Apply the current FORM_G_<i>, FORM_UD, FORM_A parameters."""
        self.u_d, self.a = u_d, a
        if gamma == self.gamma:
            return
        for i in set(self.gamma) | set(gamma):
            self.estimator.set_gamma(i, gamma.get(i, 0.0))
        self.gamma = dict(gamma)
        if self.bus is not None:
            self.bus.set_neighbours(gamma)
            publish = getattr(self.bus, "publish_gamma", None)  # in-process buses have none
            if publish is not None:
                publish(self.gamma)
        self.log.info("formation links: %s", gamma or "none (u_c = u_d)")

    def linkage_problem(self) -> Problem | None:
        """:func:`check_linkage` on the rows every reachable vehicle answers now; None without
        a Zenoh bus (no neighbours can be heard, u_c = u_d)."""
        query = getattr(self.bus, "query_gamma_rows", None)
        if query is None:
            return None
        if self.fleet_known and self.fleet_ids == [self.sysid] and not self.gamma:
            return None  # a fleet of one
        rows = {i: row for i, row in query(ROW_QUERY_TIMEOUT).items() if i != self.sysid}
        rows[self.sysid] = dict(self.gamma)
        return check_linkage(self.sysid, rows, self.fleet_ids if self.fleet_known else None)

    def step(self, t: float, xi: float, xi_dot: float,
             pos: tuple[float, float, float]) -> tuple[float, float]:
        """(u_c, u_c_dot) at simulated time t. The own xi goes out in :meth:`publish` (its
        slot may be due), once the actuator command has left: a Zenoh put costs 30-200 us
        here and the plant waits for the command only (issue 5)."""
        samples = self.channel.poll(t, pos) if self.channel is not None else []
        for ev in self.estimator.update(t, samples):
            if ev.kind == "timeout":
                self.notify(f"Neighbour {ev.sender} silent {t - ev.last_sample_t:.1f}s: dropped")
            else:
                self.notify(f"Neighbour {ev.sender} live")
        u_c, u_c_dot = self.estimator.command(t, self.u_d, self.a, xi, xi_dot)
        err = 0.0
        for _, xi_hat, _ in self.estimator.terms(t, self.u_d):
            err = max(err, abs(xi - xi_hat))
        self.error = err
        self._outgoing = (t, xi, pos)
        return u_c, u_c_dot

    def publish(self) -> None:
        """Broadcast the xi of the last :meth:`step` if this vehicle's TDMA slot is due."""
        if self._outgoing is not None and self.channel is not None:
            self.channel.maybe_publish(*self._outgoing)
        self._outgoing = None

    def link_summary(self, t: float) -> list[tuple[str, float]]:
        """Link statistics as (NAMED_VALUE_FLOAT name, value) pairs."""
        if self.channel is None:
            return []
        st = self.channel.stats(t)
        links = [st.links[i] for i in self.gamma if i in st.links]
        ages = [lk["newest_age"] for lk in links if lk["newest_age"] is not None]
        return [
            ("lnk_sent", float(st.sent)),
            ("lnk_rx", float(sum(lk["delivered"] for lk in links))),
            ("lnk_lost", float(sum(lk["lost"] + lk["out_of_range"] for lk in links))),
            ("lnk_late", float(sum(lk["late"] for lk in links))),
            ("lnk_age", max(ages) if ages else -1.0),
            ("lnk_nbrs", float(len(self.estimator.live))),
            ("lnk_rej", float(self.channel.rejected + sum(self.estimator.rejected_stale.values())
                              + sum(self.estimator.rejected_unknown.values()))),
            ("lnk_blk", float(self.channel.blacked_out)),
        ]

    def log_stats(self, t: float) -> None:
        if self.channel is not None:
            self.log.info("link stats t=%.1f: %s; estimator %s", t, self.channel.stats(t).as_dict(),
                          self.estimator.stats())
