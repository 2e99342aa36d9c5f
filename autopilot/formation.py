"""Coordination I/O shell: the vehicle's modem (comms.modem) over the Zenoh bus and the
neighbour estimate (:mod:`autopilot.neighbours`), around the pure coordination law (3.51) of
:mod:`laws.coordination`.

Per control step: take the samples the medium delivered by this simulated time, update the
neighbour estimate (dead reckoning at u_d; silent neighbours dropped after the timeout),
compute (u_c, u_c_dot) by (3.51), and hand this vehicle's xi = x - D_x to the modem in its
TDMA slot (or ALOHA draw). Which packets arrive, when and from what range is decided by the
medium in the simulated world (comms.medium), from the true positions; nothing of the channel
is computed here. The linkage weights gamma_ji come from the ``FORM_G_<i>`` parameters; the
modem keeps the deliveries of exactly the neighbours they name.

Deterministic delivery: the plant's state of each step says how many records the medium has
sent this vehicle by then (:attr:`Formation.rx_due`); before a step uses the modem's samples it
waits until the bus has brought that many, at most ``link_wait`` wall s (``autopilot
--link-wait``; 0 = never wait, for real-time runs), then goes on without them (logged and
reported in STATUSTEXT: the run may differ from another with the same seed).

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
fleet or the linkage, or replayed: comms.medium, comms.modem, autopilot.neighbours) and ``lnk_blk``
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
from comms.config import LinkConfig, parse_comms
from comms.modem import Modem, NeighbourBus
from comms.zenoh_auth import load_auth, vehicle_user
from laws.coordination import commanded_speed_and_rate
from laws.linkage import Problem, check_linkage
from scenario.defaults import MAX_VEHICLES
from scenario.loader import load_fleet

Notify = Callable[[str], None]
ROW_QUERY_TIMEOUT = 0.5  # wall s to collect the linkage rows when arming (ms on loopback)
LINK_WAIT = 1.0
"""wall s a step waits for the medium's records it is owed before it goes on without them:
well under the plant's 2 s after which it drops a silent vehicle."""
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
        self.modem = (Modem(config, sysid, fleet_ids, (), bus, step=control_period)
                      if bus is not None else None)
        self.estimator = NeighbourEstimator({}, config.timeout)
        self.plans = FleetPlans(sysid, bus, fleet_ids if fleet_known else None)
        self.gamma: dict[int, float] = {}
        self.u_d = 0.0
        self.a = 1.0
        self.error = 0.0  # max |xi_j - xi_i_hat| over the live neighbours, m
        self.link_wait = link_wait
        self.gave_up = 0  # times a step went on without the records it was owed
        self._outgoing: bytes | None = None  # this step's packet, until it is handed over
        self._t_last = -1.0
        self._tx_before = -1  # tx_count at the start of this step (-1: before the first)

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
        auth_dir = getattr(args, "zenoh_auth", None)
        auth = load_auth(auth_dir, vehicle_user(args.sysid), args.fleet) if auth_dir else None
        bus = FormationBus(args.fleet, args.sysid, [], listen=args.zenoh_listen,
                           connect=args.zenoh_connect, router=args.zenoh_router, auth=auth,
                           mesh=getattr(args, "zenoh_mesh", False))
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
        if self.modem is not None:
            self.modem.set_neighbours(gamma)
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

    @property
    def rx_due(self) -> int | None:
        return self.modem.rx_due if self.modem is not None else None

    @rx_due.setter
    def rx_due(self, count: int) -> None:
        """The medium's record count of this step, from the plant's state (comms.hil)."""
        if self.modem is not None:
            self.modem.rx_due = count

    @property
    def tx_count(self) -> int:
        """Packets handed to the modem so far, this step's included (the plant's medium waits
        for that many before it steps on)."""
        if self.modem is None:
            return 0
        return self.modem.sent + (self._outgoing is not None)

    def tx_count_moved(self) -> bool:
        """Whether :attr:`tx_count` moved at this step (or this is the first): the answer
        carries ``modem_tx`` then only, the plant keeps the last count it was told."""
        return self.tx_count != self._tx_before

    def step(self, t: float, xi: float, xi_dot: float,
             pos: tuple[float, float, float] | None = None) -> tuple[float, float]:
        """(u_c, u_c_dot) at simulated time t. The own xi goes out first (if its slot is
        due): the packet depends on nothing this step computes, and the plant's medium waits
        for it before it steps on, so it travels while the laws run. ``pos`` is not used: the
        medium takes the true position from the plant."""
        if t != self._t_last:  # a new step (a state sent again repeats the old one)
            self._t_last, self._tx_before = t, (self.modem.sent if self.modem is not None else 0)
        if self.modem is None:
            samples = []
        else:
            self._outgoing = self.modem.prepare(t, xi)
            self.publish()
            samples = self._receive(t)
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
        return u_c, u_c_dot

    def _receive(self, t: float) -> list:
        """The samples due at t, once every record owed is in (module docstring)."""
        modem = self.modem
        assert modem is not None
        modem.ingest()
        if self.link_wait > 0.0 and modem.owed():
            self._wait_for(t)
        return modem.take(t)

    def _wait_for(self, t: float) -> None:
        """Poll the bus until nothing is owed at t; give up after ``link_wait`` wall s."""
        modem = self.modem
        assert modem is not None
        deadline = time.monotonic() + self.link_wait
        wait = getattr(self.bus, "wait", None)  # comms.bus: woken by the batch's arrival
        pause = _FIRST_PAUSE
        while modem.owed():
            modem.drain_events()  # liveliness: for logs only
            if time.monotonic() >= deadline:
                modem.give_up()
                self.gave_up += 1
                why = f"no delivery within {self.link_wait:g} s wall"
                self.log.warning("t=%.2f: going on without %d record(s) the medium sent (%s): "
                                 "this run may differ from another with the same seed", t,
                                 (modem.rx_due or 0) - modem.received, why)
                self.notify(f"Medium records not in at t={t:.2f} ({why}): run may differ")
                return
            if wait is not None:
                wait(max(0.0, deadline - time.monotonic()))
            else:  # a bus that cannot wake the loop (tests): poll
                time.sleep(pause)
                pause = min(2.0 * pause, _MAX_PAUSE)
            modem.ingest()

    def publish(self) -> None:
        """Hand this step's packet (if its slot was due) to the modem."""
        if self._outgoing is not None and self.modem is not None:
            self.modem.transmit(self._outgoing)
        self._outgoing = None

    def link_summary(self, t: float) -> list[tuple[str, float]]:
        """Link statistics as (NAMED_VALUE_FLOAT name, value) pairs."""
        if self.modem is None:
            return []
        st = self.modem.stats(t)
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
            ("lnk_rej", float(self.modem.rejected + sum(self.estimator.rejected_stale.values())
                              + sum(self.estimator.rejected_unknown.values()))),
            ("lnk_blk", float(self.modem.blacked_out)),
            # Losses by cause, as the medium reported them: the loss model's draw (the SNR's
            # packet error with the acoustic model), collisions, half-duplex, out of range.
            ("lnk_snr", float(sum(lk["lost"] for lk in links))),
            ("lnk_col", float(sum(lk["collision"] for lk in links))),
            ("lnk_hd", float(sum(lk["half_duplex"] for lk in links))),
            ("lnk_oor", float(sum(lk["out_of_range"] for lk in links))),
        ]

    def log_stats(self, t: float) -> None:
        if self.modem is not None:
            self.log.info("link stats t=%.1f: %s; estimator %s", t, self.modem.stats(t).as_dict(),
                          self.estimator.stats())
