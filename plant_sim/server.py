"""The plant simulator's MAVLink shell: one UDP port per vehicle (and a Unix datagram socket
beside it for autopilots on this host, comms.plant_link), lockstep or real time.

Lockstep (default): the plant sends the state for time t to every vehicle, waits until
each has answered it with ``HIL_ACTUATOR_CONTROLS`` (``time_usec`` == t), integrates one
control period for all vehicles at once and sends t + dt. A run is as fast as the
processes allow and its result does not depend on the machine's speed.

Real time (``--realtime``, ``--speed S``): the clock follows the wall (S times faster);
each step uses the newest command each vehicle has sent (zero-order hold), and an answer
that misses its period is counted as a missed deadline, and the lateness of each cycle's
start against its schedule (start + k period) is recorded as its jitter.

Before the mission the clock is held at t = 0: the plant re-sends the initial state every
``HOLD_RESEND`` s (wall) so the autopilots have navigation data for set-up, and starts
the clock once every vehicle reports armed and in AUTO. It exits with status 0 when the
simulated time reaches the scenario's duration, after logging its timing ("finished: ..."
for people, "stats {json}" for gcs_tools / bench).

Hot path (per cycle and vehicle): one sendto and one datagram in; comms.hil's struct codec
encodes and decodes (pymavlink's parser only for anything else); the sockets are watched by one
select() over a list built once; the lockstep counts the answers still missing instead of
scanning every port.
"""

from __future__ import annotations

import json
import logging
import math
import socket
import time
from dataclasses import dataclass, field

import numpy as np

from comms import busy_wait, hil, navlink, plant_link
from comms.mavudp import is_bad, parse_datagram
from comms.plant_link import plant_local_socket
from plant_sim.medium_link import MediumLink
from plant_sim.separation import SeparationWatch, log_level, severity
from plant_sim.truth import TruthLog
from plant_sim.world import World

HOLD_RESEND = 0.05  # wall s between re-sends of the t=0 state while held
HOLD_TIMEOUT = 120.0  # wall s held at t=0 without progress before the plant gives up
HOLD_TELL = 3.0  # wall s between the "waiting for vehicles ..." texts to the armed vehicles
ORIGIN_RESEND = 1.0  # wall s between GPS_GLOBAL_ORIGIN messages while held
LOCKSTEP_RESEND = 0.2  # wall s of silence before the current state is sent again
DEAD_AFTER = 2.0  # wall s without an answer before a vehicle leaves the lockstep
PACE_SLACK = 0.02  # wall s --max-speed may fall behind its pace and make up (oversleeping)
MAX_DATAGRAMS_PER_SOCKET = 64  # per _receive call: a flood on one port cannot stall the others
_MAX_DATAGRAM = 65535


Address = tuple[str, int] | str | bytes  # UDP (host, port), or a Unix datagram peer's name


class HoldTimeout(RuntimeError):
    """The clock was held at t=0 for ``hold_timeout`` wall s without progress."""


@dataclass
class Port:
    """The plant's end of one vehicle's link."""

    sysid: int
    index: int
    sock: socket.socket
    framer: hil.Framer
    local: socket.socket | None = None  # the Unix datagram socket beside it (comms.plant_link)
    addr: tuple[str, int] | str | bytes | None = None
    tx: socket.socket | None = None  # the socket ``addr`` was heard on (answers go back on it)
    mode: int = 0
    answered_us: int = -1
    dead: bool = False
    bad: int = 0
    wrong_sender: int = 0
    foreign: int = 0  # frames with this sysid from another address while the vehicle answers
    last_rx: float = -math.inf  # wall time of the last frame from ``addr``
    stats: dict[str, int] = field(default_factory=lambda: {"answers": 0})

    def send(self, data: bytes) -> None:
        """To the vehicle's address, on the socket it was heard on (OSError as sendto's)."""
        assert self.tx is not None and self.addr is not None
        self.tx.sendto(data, self.addr)


class PlantServer:
    """Owns the clock, the sockets and the world; ``run()`` until the duration is reached."""

    def __init__(self, world: World, ports: dict[int, int], bind: str, duration: float,
                 realtime: bool, speed: float, log: logging.Logger,
                 max_speed: float | None = None, hold_timeout: float = HOLD_TIMEOUT,
                 separation: SeparationWatch | None = None,
                 truth: TruthLog | None = None) -> None:
        self.world = world
        self.separation = separation  # the true separation of every pair (plant_sim.separation)
        self.truth = truth  # the true states to the run folder (plant_sim.truth)
        self.hold_timeout = hold_timeout  # 0: hold for ever
        # Lockstep: at most max_speed simulated s per wall s (None: as fast as the machine).
        self.max_speed = None if realtime else max_speed
        self.log = log
        self.duration = duration
        self.realtime = realtime
        self.speed = speed
        self.mav = hil.new_mavlink(hil.PLANT_SYSID, hil.PLANT_COMPID)
        self.ports: list[Port] = []
        for index, sysid in enumerate(world.ids):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((bind, ports[sysid]))
            sock.setblocking(False)
            self.ports.append(Port(sysid, index, sock, hil.Framer(hil.PLANT_SYSID,
                                                                  hil.PLANT_COMPID),
                                   plant_local_socket(ports[sysid])))
        # The local sockets first: select() reports in list order, and launched autopilots use
        # them.
        self._socks = ([p.local for p in self.ports if p.local is not None]
                       + [p.sock for p in self.ports])
        self._by_sock = {s: p for p in self.ports for s in (p.sock, p.local) if s is not None}
        self.dt_us = int(round(1e6 / world.control_rate))
        self.step = 0
        self.stop_requested = False
        self.cycle_times: list[float] = []
        self.lateness: list[float] = []  # real time: cycle start minus its scheduled time, s
        self.missed_deadlines = 0
        self._missing: set[int] = set()  # lockstep: ports that have not answered this step
        # Lockstep only: there the answers are quick (comms.busy_wait).
        self.spin = busy_wait.budget(busy_wait.PLANT_SPIN, realtime=realtime)
        self.medium: MediumLink | None = None  # the acoustic medium (plant_sim.medium_link)

    @property
    def t_us(self) -> int:
        return self.step * self.dt_us

    # ------------------------------------------------------------------ I/O
    def _send_state(self) -> None:
        t_us = self.t_us
        medium = self.medium
        if self.world.nav_sensors is not None:  # navigation: ins (plant_sim.nav_sensors)
            self._send_measurements(t_us, medium)
        else:
            for p, row in zip(self.ports, self.world.navigation(t_us), strict=True):
                if p.addr is not None:
                    prefix = medium.state_prefix(p, t_us) if medium is not None else b""
                    try:
                        p.send(prefix + p.framer.state(t_us, row))
                    except OSError as e:
                        self.log.debug("send to vehicle %d failed: %s", p.sysid, e)
        if self.truth is not None:  # after the states: written while the vehicles compute
            self.truth.record(t_us, self.world.states)  # plant_sim.truth

    def _send_measurements(self, t_us: int, medium: MediumLink | None) -> None:
        for p, sample in zip(self.ports, self.world.nav_samples(t_us), strict=True):
            if p.addr is not None:
                data = b"".join(p.framer.frame(m.msg_id, m.crc_extra, m.payload)
                                for m in navlink.encode(sample))
                if medium is not None:
                    data = medium.state_prefix(p, t_us) + data
                try:
                    p.send(data)
                except OSError as e:
                    self.log.debug("send to vehicle %d failed: %s", p.sysid, e)

    def _send_origin(self) -> None:
        o = self.world.origin
        for p in self.ports:
            if p.addr is not None:
                try:
                    p.send(p.framer.origin(o.lat, o.lon, o.alt))
                except OSError:
                    pass

    def _receive(self, timeout: float, spin: float = 0.0) -> None:
        """Wait up to ``timeout`` wall s for datagrams (busy-waiting ``spin`` s of it first, see
        comms.busy_wait) and take in every one waiting."""
        # select() rather than epoll/poll: microsecond timeouts (the others round up to whole
        # milliseconds), which the real-time mode's deadlines need.
        missing = self._missing
        waiting = bool(missing)  # for answers (lockstep, real time), not while held at t = 0
        for sock in busy_wait.wait_readable(self._socks, timeout, spin):
            p = self._by_sock[sock]
            for _ in range(MAX_DATAGRAMS_PER_SOCKET):
                try:
                    data, addr = sock.recvfrom(_MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                self._take(p, sock, data, addr)
                if waiting and p.index not in missing:
                    # Its answer is in: the next select() reports anything else waiting, and
                    # the cycle does not pay a failing recvfrom per vehicle.
                    break

    def _take(self, p: Port, sock: socket.socket, data: bytes, addr: Address) -> None:
        if self.medium is not None:
            data = self.medium.take_answer(p, data, addr)
        fast = hil.decode_actuators_datagram(data)
        if fast is None:
            self._take_slow(p, sock, data, addr)
            return
        for sysid, act in fast:
            if sysid != p.sysid:
                p.wrong_sender += 1
                continue
            if p.addr != addr and not self._new_address(p, sock, addr):
                continue
            p.last_rx = time.monotonic()
            self._apply(p, act)

    def _take_slow(self, p: Port, sock: socket.socket, data: bytes, addr: Address) -> None:
        """Any datagram the fast codec does not take (hello HEARTBEATs, garbage...)."""
        for msg in parse_datagram(self.mav, data):  # per datagram: ports share the parser
            if is_bad(msg):
                p.bad += 1
                continue
            if msg.get_srcSystem() != p.sysid:
                # Only vehicle j may drive vehicle j's actuators.
                p.wrong_sender += 1
                continue
            if p.addr != addr and not self._new_address(p, sock, addr):
                continue
            p.last_rx = time.monotonic()
            act = hil.decode_actuators(msg)
            if act is not None:
                self._apply(p, act)

    def _new_address(self, p: Port, sock: socket.socket, addr: Address) -> bool:
        """Take ``addr`` as vehicle p's address: the first one, or a new one once the current
        one has been silent for DEAD_AFTER (a restarted autopilot). Another process claiming
        system id j while vehicle j answers is refused (counted in ``foreign``): it must not
        drive j's actuators nor receive its states."""
        if p.addr is not None and time.monotonic() - p.last_rx < DEAD_AFTER:
            p.foreign += 1
            return False
        first = p.addr is None
        p.addr, p.tx = addr, sock
        self.log.info("vehicle %d at %s", p.sysid, plant_link.describe(addr))
        if first:
            self._send_origin()
        else:  # a restarted autopilot needs the origin again, also once the clock runs
            o = self.world.origin
            try:
                p.send(p.framer.origin(o.lat, o.lon, o.alt))
            except OSError:
                pass
        return True

    def _apply(self, p: Port, act: hil.ActuatorSample) -> None:
        """Take one HIL_ACTUATOR_CONTROLS of vehicle ``p`` (it sent it: checked)."""
        p.mode = act.mode
        # In lockstep only the answer to the current state counts; in real time the
        # newest answer wins (zero-order hold), an older one is dropped.
        current = act.time_usec == self.t_us
        if not (current or (self.realtime and act.time_usec > p.answered_us)):
            return
        if self.world.set_command(p.index, act.pitch, act.yaw, act.thrust):
            p.bad += 1
        if current:
            p.stats["answers"] += 1
            self._missing.discard(p.index)
            if p.dead:
                p.dead = False
                self.log.warning("t=%.2f: vehicle %d answers again: back in the lockstep",
                                 self.t_us * 1e-6, p.sysid)
        p.answered_us = act.time_usec

    # ------------------------------------------------------------------ phases
    def _hold(self) -> bool:
        """Hold the clock at 0 until every vehicle is armed and in AUTO; False if stopped.

        Every ``HOLD_TELL`` s the vehicles already armed and in AUTO get a STATUSTEXT naming
        the ones they wait for (the autopilot relays it to its ground stations). With no
        progress (a vehicle appearing, arming or starting) for ``hold_timeout`` wall s, raise
        :class:`HoldTimeout` naming the vehicles that never armed, or were never heard.
        """
        next_state = next_origin = next_tell = 0.0
        waiting_for: set[int] = set()
        progress = time.monotonic()
        heard = 0
        while not self.stop_requested:
            wall = time.monotonic()
            if wall >= next_state:
                next_state = wall + HOLD_RESEND
                self._send_state()
            if wall >= next_origin:
                next_origin = wall + ORIGIN_RESEND
                self._send_origin()
            self._receive(HOLD_RESEND)
            pending = {p.sysid for p in self.ports if (p.mode & hil.ARMED_AUTO) != hil.ARMED_AUTO}
            now_heard = sum(p.addr is not None for p in self.ports)
            if pending != waiting_for or now_heard != heard:
                progress = wall
                heard = now_heard
            if pending != waiting_for:
                waiting_for = pending
                next_tell = wall  # tell the armed vehicles at once
                if pending:
                    self.log.info("clock held at t=0, waiting for vehicles %s to arm and start",
                                  sorted(pending))
            if not pending:
                self.log.info("all vehicles armed and in AUTO: clock started")
                # Step 0 waits for fresh answers to the t=0 state, now that all run AUTO.
                for p in self.ports:
                    p.answered_us = -1
                return True
            if wall >= next_tell:
                next_tell = wall + HOLD_TELL
                self._tell_held(sorted(pending))
            if self.hold_timeout > 0 and wall - progress > self.hold_timeout:
                raise HoldTimeout(self._hold_problem(sorted(pending)))
        return False

    def _hold_text(self, pending: list[int]) -> str:
        unheard = [p.sysid for p in self.ports if p.addr is None]
        text = f"Clock held at t=0: waiting for vehicle(s) {', '.join(map(str, pending))}"
        return text + (f" (never heard: {', '.join(map(str, unheard))})" if unheard else "")

    def _hold_problem(self, pending: list[int]) -> str:
        return (f"{self._hold_text(pending)} to arm and start: no progress for "
                f"{self.hold_timeout:g} s wall (--hold-timeout), giving up")

    def _tell_held(self, pending: list[int]) -> None:
        """STATUSTEXT ``held: <ids>`` (comms.hil) to each vehicle already armed and in AUTO."""
        frame = self.mav.statustext_encode(hil.mavlink2.MAV_SEVERITY_NOTICE,
                                           hil.held_text(pending)).pack(self.mav)
        for p in self.ports:
            if p.addr is None or (p.mode & hil.ARMED_AUTO) != hil.ARMED_AUTO:
                continue
            try:
                p.send(frame)
            except OSError:
                pass

    def _watch(self, final: bool = False) -> None:
        """The separation watch's reports of this step (or the end): logged, and sent as
        STATUSTEXT to the pair's vehicles, which relay them to the GCS (plant_sim.separation)."""
        if self.separation is None:
            return
        for r in self.separation.step(self.t_us * 1e-6, self.world.states, final):
            self.log.log(log_level(r), "separation: %s", r.text())
            frame = self.mav.statustext_encode(severity(r), r.text().encode()).pack(self.mav)
            for p in (p for p in self.ports if p.sysid in r.pair and p.addr is not None):
                try:
                    p.send(frame)
                except OSError:
                    pass
        if final:
            self.log.info("safety %s", json.dumps(self.separation.summary()))

    def _settle_and_advance(self, wait: bool) -> None:
        """The medium takes this step's packets (waiting for the announced ones if ``wait``)
        and the world integrates one period: inside the medium's settle, which runs it while
        the packets travel (plant_sim.medium_link)."""
        if self.medium is None:
            self._advance()
        else:
            self.medium.settle(self.t_us, self.ports, self._advance, wait=wait)

    def _advance(self) -> None:
        self.world.advance(self.dt_us * 1e-6)

    def _run_lockstep(self) -> None:
        """Advance one period once every live vehicle has answered the current state.

        A vehicle silent for ``DEAD_AFTER`` wall seconds (its process died or hangs) leaves
        the lockstep: its actuators are zeroed, so it drifts with the propeller stopped and
        the fins centred, and the others go on. It rejoins when it answers a state again.
        Waiting costs no simulated time, so the bound is one control period of sim time.
        With ``max_speed`` the loop also never runs ahead of ``max_speed`` x real time (a paced
        lockstep: the same result, at a pace a viewer or a fault-injection test can follow).
        """
        n_steps = int(math.ceil(self.duration * 1e6 / self.dt_us - 1e-9))
        perf = time.perf_counter
        ports, missing = self.ports, self._missing
        answered_in = 0.0  # wall s from the state sent to the last answer, previous cycle
        period = self.dt_us * 1e-6 / self.max_speed if self.max_speed is not None else 0.0
        paced_until = time.monotonic()  # wall time the pace allows the last step to end
        while self.step < n_steps and not self.stop_requested:
            t0 = perf()
            t_us = self.t_us
            missing.update(p.index for p in ports if not p.dead and p.answered_us != t_us)
            if self.medium is not None:
                self.medium.deliver(t_us)
            self._send_state()
            sent = first = time.monotonic()
            # Busy-wait only while the answers came within the budget last cycle: with more
            # autopilots than CPUs a spinning plant takes the CPU they need (comms.hil).
            spin = self.spin if answered_in < self.spin else 0.0
            while missing and not self.stop_requested:
                self._receive(LOCKSTEP_RESEND, spin)
                if not missing:
                    break
                now = time.monotonic()
                if now - first > DEAD_AFTER:
                    for p in [ports[i] for i in missing]:
                        missing.discard(p.index)
                        p.dead = True
                        self.world.set_command(p.index, 0.0, 0.0, 0.0)
                        self.log.warning(
                            "t=%.2f: vehicle %d silent for %.1f s wall: left the lockstep, "
                            "drifting with zero thrust", t_us * 1e-6, p.sysid, now - first)
                elif now - sent > LOCKSTEP_RESEND:
                    self._send_state()  # a datagram may have been lost
                    sent = now
            answered_in = time.monotonic() - first
            self._settle_and_advance(wait=True)
            self.step += 1
            self._watch()
            self.cycle_times.append(perf() - t0)
            if self.max_speed is not None:
                paced_until += period
                ahead = paced_until - time.monotonic()
                if ahead > 0.0:
                    time.sleep(ahead)
                elif ahead < -PACE_SLACK:  # a stall, a slow machine: no burst to catch up
                    paced_until -= ahead
                # else a little behind: a sleep overslept (bench/README.md, "The paced lockstep
                # keeps its pace"); the next steps make it up by not sleeping.

    def _run_realtime(self) -> None:
        n_steps = int(math.ceil(self.duration * 1e6 / self.dt_us - 1e-9))
        period = self.dt_us * 1e-6 / self.speed
        missing = self._missing
        start = time.monotonic()
        while self.step < n_steps and not self.stop_requested:
            t0 = time.monotonic()
            self.lateness.append(t0 - (start + self.step * period))
            missing.update(range(len(self.ports)))
            if self.medium is not None:
                self.medium.deliver(self.t_us)
            self._send_state()
            deadline = start + (self.step + 1) * period
            answered = False
            while True:
                now = time.monotonic()
                if not answered and not missing:
                    answered = True  # every vehicle answered within the period
                    self.cycle_times.append(now - t0)
                left = deadline - now
                if left <= 0:
                    break
                self._receive(left)
            self.missed_deadlines += len(missing)
            missing.clear()
            self._settle_and_advance(wait=False)
            self.step += 1
            self._watch()

    def run(self) -> int:
        wall0 = time.monotonic()
        if not self._hold():
            self.log.info("stopped while held at t=0")
            return 0
        started = time.monotonic()
        self._watch()
        if self.realtime:
            self._run_realtime()
        else:
            self._run_lockstep()
        self._watch(final=True)
        wall = time.monotonic() - started
        stats = self.stats(wall, started - wall0)
        self.log.info(
            "finished: t=%.2f s simulated in %.2f s wall (%.1fx real time; set-up %.2f s), "
            "cycle median %.0f us p99 %.0f us, missed deadlines %d, bad packets %s",
            stats["sim_s"], wall, stats["realtime_factor"], stats["setup_s"],
            stats["cycle_median_us"] or 0.0, stats["cycle_p99_us"] or 0.0, self.missed_deadlines,
            {p.sysid: p.bad for p in self.ports},
        )
        self.log.info("stats %s", json.dumps(stats))
        nav = self.world.nav_sensors
        if nav is not None and nav.usbl_links:  # plant_sim.nav_sensors
            self.log.info("usbl fixes: %d sent, %s", nav.usbl_sent, "through the medium" if
                          nav.medium is not None else json.dumps({vid: link.stats for vid, link
                          in zip(self.world.ids, nav.usbl_links, strict=True)}))
        return 0

    def stats(self, wall: float, setup: float) -> dict[str, object]:
        """Timing of the run. cycle_*: lockstep, send to advance; real time, send until the
        last vehicle answered (cycles where one missed are left out). lateness_*: real time,
        cycle start behind its schedule. missed_fraction: of vehicle-cycles."""
        sim = self.step * self.dt_us * 1e-6

        def pct(values: list[float], q: float) -> float | None:
            return float(np.percentile(values, q)) * 1e6 if values else None

        n = len(self.ports)
        return {
            "mode": "realtime" if self.realtime else "lockstep",
            "speed": self.speed if self.realtime else None,
            "vehicles": n, "steps": self.step, "sim_s": sim, "wall_s": wall, "setup_s": setup,
            "realtime_factor": sim / wall if wall > 0 else math.inf,
            "cycle_median_us": pct(self.cycle_times, 50), "cycle_p99_us": pct(self.cycle_times, 99),
            "missed_deadlines": self.missed_deadlines,
            "missed_fraction": self.missed_deadlines / (n * self.step) if self.step else 0.0,
            "lateness_median_us": pct(self.lateness, 50), "lateness_p99_us": pct(self.lateness, 99),
            "lateness_max_us": max(self.lateness) * 1e6 if self.lateness else None,
            "bad_packets": sum(p.bad for p in self.ports),
            "wrong_sender": sum(p.wrong_sender for p in self.ports),
            "foreign": sum(p.foreign for p in self.ports),
            "medium": self.medium.stats() if self.medium is not None else None,
        }

    def close(self) -> None:
        for p in self.ports:
            p.sock.close()
            if p.local is not None:
                p.local.close()
        if self.truth is not None:
            self.truth.close()
