"""Coordination I/O shell: the Zenoh bus, the simulated acoustic channel and the
neighbour estimate (:mod:`autopilot.neighbours`), around the pure coordination law (3.51) of
:mod:`laws.coordination`.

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
and checks what Theorem 3.5 needs of the whole matrix (:func:`laws.linkage.check_linkage`):
every vehicle of the fleet answered, the matrix is symmetric (gamma_ij = gamma_ji) and its
graph connected. The fleet is the scenario's vehicles (``--comms``), else the vehicles that answer.

Link statistics in telemetry (:meth:`Formation.link_summary`, NAMED_VALUE_FLOAT): ``lnk_sent``,
``lnk_rx``, ``lnk_lost``, ``lnk_late``, ``lnk_age``, ``lnk_nbrs`` (autopilot.telemetry), and
``lnk_rej`` (samples dropped as bad, from the future, with an implausible seq, from outside the
fleet or the linkage, or replayed: comms.channel, autopilot.neighbours) and ``lnk_blk``
(samples lost in a ``comms.blackout`` window); ``lnk_lost`` by cause: ``lnk_snr`` (the loss
model's draw: the packet error at the SNR of its range with ``comms.loss.model: acoustic``),
``lnk_col`` (collisions), ``lnk_hd`` (half-duplex: sent while this vehicle's modem transmitted),
``lnk_oor`` (out of range).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from autopilot.neighbours import NeighbourEstimator
from comms.bus import FormationBus
from comms.channel import FormationChannel, NeighbourBus
from comms.config import LinkConfig, parse_comms
from laws.linkage import Problem, check_linkage
from scenario.defaults import MAX_VEHICLES
from scenario.loader import load_fleet

Notify = Callable[[str], None]
ROW_QUERY_TIMEOUT = 0.5  # wall s to collect the linkage rows when arming (ms on loopback)


def load_link_config(path: str | None, sysid: int) -> tuple[LinkConfig, list[int]]:
    """The ``comms`` section and the vehicle ids (for the TDMA slots) of a scenario file.

    The file is read by the scenario loader (scenario.loader.load_fleet: the checks the plant
    and the GCS apply), so every problem is the same ConfigError naming it. Without a file:
    the default link model and every possible vehicle id.
    """
    if path is None:
        return parse_comms(None), list(range(1, MAX_VEHICLES + 1))
    config, ids = load_fleet(path)
    return config, sorted(set(ids) | {sysid})


class Formation:
    """Vehicle j's side of the formation: its link to the neighbours and its u_c."""

    def __init__(self, sysid: int, config: LinkConfig, fleet_ids: list[int],
                 bus: NeighbourBus | None, control_period: float, log: logging.Logger,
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
            self.bus.publish_gamma(self.gamma)
        self.log.info("formation links: %s", gamma or "none (u_c = u_d)")

    def linkage_problem(self) -> Problem | None:
        """:func:`check_linkage` on the rows every reachable vehicle answers now; None without
        a Zenoh bus (no neighbours can be heard, u_c = u_d)."""
        if self.bus is None:
            return None
        if self.fleet_known and self.fleet_ids == [self.sysid] and not self.gamma:
            return None  # a fleet of one
        rows = {i: row for i, row in self.bus.query_gamma_rows(ROW_QUERY_TIMEOUT).items()
                if i != self.sysid}
        rows[self.sysid] = dict(self.gamma)
        return check_linkage(self.sysid, rows, self.fleet_ids if self.fleet_known else None)

    def step(self, t: float, xi: float, xi_dot: float,
             pos: tuple[float, float, float]) -> tuple[float, float]:
        """(u_c, u_c_dot) at simulated time t. The own xi goes out in :meth:`publish` (its
        slot may be due), once the actuator command has left: a Zenoh put costs 30-200 us
        and the plant waits for the command only."""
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
            ("lnk_lost", float(sum(lk["lost"] + lk["out_of_range"] + lk["collision"]
                                   + lk["half_duplex"] for lk in links))),
            ("lnk_late", float(sum(lk["late"] for lk in links))),
            ("lnk_age", max(ages) if ages else -1.0),
            ("lnk_nbrs", float(len(self.estimator.live))),
            ("lnk_rej", float(self.channel.rejected + sum(self.estimator.rejected_stale.values())
                              + sum(self.estimator.rejected_unknown.values()))),
            ("lnk_blk", float(self.channel.blacked_out)),
            # Losses by cause (issue 17): the loss model's draw (the SNR's packet error with
            # the acoustic model), collisions, half-duplex, out of range.
            ("lnk_snr", float(sum(lk["lost"] for lk in links))),
            ("lnk_col", float(sum(lk["collision"] for lk in links))),
            ("lnk_hd", float(sum(lk["half_duplex"] for lk in links))),
            ("lnk_oor", float(sum(lk["out_of_range"] for lk in links))),
        ]

    def log_stats(self, t: float) -> None:
        if self.channel is not None:
            self.log.info("link stats t=%.1f: %s; estimator %s", t, self.channel.stats(t).as_dict(),
                          self.estimator.stats())
