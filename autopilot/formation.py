"""Coordination I/O shell: the Zenoh bus, the simulated acoustic channel and the
neighbour estimate (:mod:`autopilot.neighbours`), around the pure coordination law (3.51) of
:mod:`laws.coordination`.

Per control step: take the samples the channel hands over at this simulated time, update
the neighbour estimate (dead reckoning at u_d; silent neighbours dropped after the
timeout), compute (u_c, u_c_dot) by (3.51), and broadcast this vehicle's xi = x - D_x in
its TDMA slot. The linkage weights gamma_ji come from the ``FORM_G_<i>`` parameters; the
bus subscribes to exactly the neighbours they name.

Deterministic delivery: before a step uses the channel's samples, it waits until the
channel holds every neighbour broadcast that can be due at that step (comms.arrivals), at most
``link_wait`` wall s (``autopilot --link-wait``; 0 = never wait, for real-time runs). A neighbour
whose Zenoh session closes, or that stays silent that long, is given up on (logged and reported
in STATUSTEXT: the run may differ from another with the same seed) until its next packet.

Without a bus (``--no-zenoh``) or without neighbours, u_c = u_d: each vehicle keeps its
line at the formation speed.

Linkage check before arming (:meth:`Formation.linkage_problem`): an autopilot sees only its own
row of the linkage matrix (its FORM_G_<i>), so each one answers its row on Zenoh
(``formation/<fleet>/<sysid>/gamma``, comms.bus) and, when asked to arm, collects everyone's rows
and checks what Theorem 3.5 needs of the whole matrix (:func:`laws.linkage.check_linkage`):
every vehicle of the fleet answered, the matrix is symmetric (gamma_ij = gamma_ji) and its
graph connected. The fleet is the scenario's vehicles (``--comms``), else the vehicles that answer.

The same bus carries the preflight plan handshake (:attr:`Formation.plans`,
autopilot.fleet_plans): every vehicle's speed schedule, so that none starts a mission that
disagrees with another's (u_d must be the same for the whole formation).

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
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from autopilot.fleet_plans import FleetPlans
from autopilot.neighbours import NeighbourEstimator
from comms.bus import FormationBus
from comms.channel import FormationChannel, NeighbourBus
from comms.config import LinkConfig, parse_comms
from laws.coordination import commanded_speed_and_rate
from laws.linkage import Problem, check_linkage
from scenario.defaults import MAX_VEHICLES
from scenario.loader import load_fleet

Notify = Callable[[str], None]
ROW_QUERY_TIMEOUT = 0.5  # wall s to collect the linkage rows when arming (ms on loopback)
LINK_WAIT = 1.0
"""wall s a step waits for a neighbour's owed broadcast (comms.arrivals) before it gives up on
that neighbour: well under the plant's 2 s after which it drops a silent vehicle."""
_FIRST_PAUSE = 20e-6  # wall s: the wait polls the bus, pausing 20 us, 40 us, ... up to 1 ms
_MAX_PAUSE = 1e-3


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
                 fleet_known: bool = False, link_wait: float = LINK_WAIT) -> None:
        self.sysid = sysid
        self.fleet_ids = list(fleet_ids)
        self.fleet_known = fleet_known  # fleet_ids are the scenario's vehicles, not 1..32
        self.config = config
        self.bus = bus
        self.log = log
        self.notify: Notify = log.info
        self.channel = (
            FormationChannel(config, sysid, fleet_ids, [i for i in fleet_ids if i != sysid], bus,
                             step=control_period)
            if bus is not None else None
        )
        self.estimator = NeighbourEstimator({}, config.timeout)
        self.plans = FleetPlans(sysid, bus, fleet_ids if fleet_known else None)
        self.gamma: dict[int, float] = {}
        self.u_d = 0.0
        self.a = 1.0
        self.error = 0.0  # max |xi_j - xi_i_hat| over the live neighbours, m
        self.link_wait = link_wait
        self.gave_up = 0  # times a step went on without a neighbour's owed broadcast
        self._outgoing: tuple[float, float, tuple[float, float, float]] | None = None

    @classmethod
    @contextmanager
    def open(cls, args: argparse.Namespace, log: logging.Logger,
             control_period: float = 0.01) -> Iterator[Formation]:
        config, ids = load_link_config(args.comms, args.sysid)
        known = args.comms is not None
        wait = getattr(args, "link_wait", LINK_WAIT)
        if args.no_zenoh:
            yield cls(args.sysid, config, ids, None, control_period, log, known, wait)
            return
        bus = FormationBus(args.fleet, args.sysid, [], listen=args.zenoh_listen,
                           connect=args.zenoh_connect, router=args.zenoh_router)
        with bus:
            yield cls(args.sysid, config, ids, bus, control_period, log, known, wait)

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
        samples = self._receive(t, pos) if self.channel is not None else []
        for ev in self.estimator.update(t, samples):
            if ev.kind == "timeout":
                self.notify(f"Neighbour {ev.sender} silent {t - ev.last_sample_t:.1f}s: dropped")
            else:
                self.notify(f"Neighbour {ev.sender} live")
        terms = self.estimator.terms(t, self.u_d)  # once: for (3.51) and the formation error
        u_c, u_c_dot = commanded_speed_and_rate(self.u_d, self.a, xi, xi_dot, terms)
        err = 0.0
        for _, xi_hat, _ in terms:
            err = max(err, abs(xi - xi_hat))
        self.error = err
        self._outgoing = (t, xi, pos)
        return u_c, u_c_dot

    def _receive(self, t: float, pos: tuple[float, float, float]) -> list:
        """The samples due at t, once every owed broadcast is in (module docstring)."""
        channel = self.channel
        assert channel is not None
        channel.ingest(t)
        if self.link_wait > 0.0 and self.gamma:
            owed = channel.owed(t, self.gamma)
            if owed:
                self._wait_for(t, owed)
        return channel.take(t, pos)

    def _wait_for(self, t: float, owed: list[int]) -> None:
        """Poll the bus until nothing is owed at t; give up on a neighbour whose session
        closed at once, on the others after ``link_wait`` wall s."""
        channel = self.channel
        assert channel is not None
        deadline = time.monotonic() + self.link_wait
        pause = _FIRST_PAUSE
        while owed:
            for ev in channel.drain_events():
                if not ev.alive and ev.sender in owed:
                    self._give_up(t, ev.sender, "its Zenoh session closed")
            if time.monotonic() >= deadline:
                for i in channel.owed(t, owed):
                    self._give_up(t, i, f"no broadcast within {self.link_wait:g} s wall")
            time.sleep(pause)
            pause = min(2.0 * pause, _MAX_PAUSE)
            channel.ingest(t)
            owed = channel.owed(t, owed)

    def _give_up(self, t: float, sender: int, why: str) -> None:
        self.channel.give_up(sender)  # type: ignore[union-attr]
        self.gave_up += 1
        self.log.warning("t=%.2f: going on without neighbour %d's due sample (%s): this run may "
                         "differ from another with the same seed", t, sender, why)
        self.notify(f"Neighbour {sender} sample not in at t={t:.2f} ({why}): run may differ")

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
            # Losses by cause: the loss model's draw (the SNR's packet error with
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
