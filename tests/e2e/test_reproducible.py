"""A lockstep run is a function of its scenario and seed.

Unit level: the hand-over step of every neighbour sample does not depend on when the transport
brings it, either way (vehicle -> medium, medium -> vehicle: comms.medium, comms.modem, the
counts of comms.hil), and records that never come cost one bounded wait.
End to end: two runs of one scenario, one at full speed and pinned, one paced (--max-speed 4)
and unpinned, give identical telemetry.csv (every column but the wall-clock ones), for the paper's
perfect link (the full-speed run is the suite's shared paper run, tests/conftest.py) and for a
bursty lossy link with range-dependent latency and for the plant's sensor noise; and so does a
paced paper run in which one autopilot stalls long enough for the plant to send its state
again to every vehicle.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import random
import signal
import time
from pathlib import Path

import pytest
import yaml

from autopilot.formation import Formation
from comms.config import parse_comms
from comms.medium import Medium
from comms.memory_network import MemoryNetwork
from comms.modem import Modem
from tests.helpers.e2e import SCENARIOS, autopilot_pid, finish_mission, run_mission, start_mission
from tests.helpers.faults import wait_for
from tests.helpers.medium import FleetOnMedium

DT = 0.01
ORIGIN = (0.0, 0.0, 0.0)


class _SlowNetwork(MemoryNetwork):
    """A MemoryNetwork whose records take 0..max_steps control steps to reach a vehicle and
    whose packets reach the medium only when it waits for them (random order of arrival)."""

    def __init__(self, medium: Medium, rng: random.Random, max_steps: int) -> None:
        super().__init__(medium)
        self.rng, self.max_steps = rng, max_steps
        self.in_flight: list[list] = []  # [steps left, receiver, batch]

    def deliver(self, t: float, positions) -> None:
        assert self.relay is not None
        for j, batch in self.relay.step(t, positions).items():
            self.in_flight.append([self.rng.randint(0, self.max_steps), j, batch])

    def settle_announced(self, t: float, positions, announced: dict[int, int]) -> None:
        """The plant's settle: it takes the packets as they come, until it holds as many from
        each vehicle as the vehicle announced."""
        assert self.relay is not None
        waiting, self.outbox = self.outbox, []
        self.rng.shuffle(waiting)  # other senders' packets come in any order
        waiting.sort(key=lambda item: item[0])  # plant_sim.medium_link: by sender, stable
        for sender, data in waiting:
            self.relay.take(sender, data, t, positions)
        assert all(self.relay.taken[i] >= n for i, n in announced.items())

    def tick(self, everything: bool = False) -> None:
        keep = []
        for item in self.in_flight:
            item[0] -= 1
            if item[0] < 0 or everything:
                self._buses[item[1]].inbox.append(item[2])
            else:
                keep.append(item)
        self.in_flight = keep


def _hand_overs(comms: dict, max_steps: int, seed: int) -> list[tuple[int, int, int, float]]:
    """(receiver, sender, seq, step) of every hand-over in 30 s of three vehicles."""
    cfg = parse_comms(comms)
    ids = [1, 2, 3]
    medium = Medium(cfg, ids, DT)
    net = _SlowNetwork(medium, random.Random(seed), max_steps)
    modems = {j: Modem(cfg, j, ids, [i for i in ids if i != j], net.bus(j), step=DT)
              for j in ids}
    out = []
    for k in range(3000):
        t = k * DT
        positions = {j: (t * 2.0 + 300.0 * j, 0.0, 50.0) for j in ids}
        net.deliver(t, positions)
        if not max_steps:
            net.tick(everything=True)
        for j in ids:
            modem = modems[j]
            modem.rx_due = net.rx_due(j)  # what the plant's state of t says
            modem.ingest()
            while modem.owed():  # what the wait does, in one process
                assert max_steps, "an instant network never owes anything"
                net.tick(everything=True)
                modem.ingest()
            got = modem.take(t)
            assert not [s for s in got if s.late]
            out += [(j, s.sender, s.seq, round(t, 2)) for s in got]
        for j in ids:
            data = modems[j].prepare(t, 2.0 * t)
            if data is not None:
                modems[j].transmit(data)
        net.settle_announced(t, positions, {j: modems[j].sent for j in ids})
        net.tick()
    return out


@pytest.mark.parametrize("comms", [
    {"period": 0.1, "latency": 0.0},
    {"period": 1.0, "latency": 0.5, "loss": {"model": "bernoulli", "p": 0.3}, "seed": 7},
    {"period": 0.5, "latency": "range", "airtime": 0.05, "max_range": 900.0,
     "loss": {"model": "gilbert-elliott", "p_gb": 0.1, "p_bg": 0.3, "loss_good": 0.05,
              "loss_bad": 0.8}, "seed": 3},
])
def test_hand_over_steps_do_not_depend_on_the_transport(comms):
    instant = _hand_overs(comms, 0, 0)
    assert instant, "nothing was delivered"
    for seed in (1, 2):
        assert _hand_overs(comms, 30, seed) == instant
    if comms["latency"] == 0.0:
        # latency 0: each sample is used at the step after the one it was sent at
        # TDMA: vehicle k of n broadcasts at m period + k period / n, on the first control step
        # at or after it (comms.schedule): 0, 0.0333 -> 0.04, 0.0667 -> 0.07 s.
        first = {1: 0.0, 2: 0.04, 3: 0.07}
        for _j, i, seq, t in instant:
            assert t == pytest.approx(first[i] + 0.1 * seq + DT)


def test_latency_zero_means_the_next_step():
    fleet = FleetOnMedium(parse_comms({"period": 0.1, "latency": 0.0}), [1, 2], DT)
    pos = {1: ORIGIN, 2: ORIGIN}
    assert fleet.step(0.0, pos, xi=lambda j, t: 5.0)[2] == []  # sent at this step: not yet
    (s,) = fleet.step(DT, pos)[2]
    assert (s.t, s.due, s.late, s.xi) == (0.0, pytest.approx(DT), False, 5.0)


class _SilentBus:
    """A bus on which the neighbour never says anything; optionally its session closes."""

    def __init__(self, closes: bool = False) -> None:
        self.closes = closes
        self.neighbours = (2,)

    def publish(self, payload: bytes) -> None:
        pass

    def drain(self) -> list:
        return []

    def drain_events(self) -> list:
        if not self.closes:
            return []
        from comms.bus import LivelinessEvent

        return [LivelinessEvent(2, False, time.monotonic())]

    def set_neighbours(self, neighbours) -> None:
        pass

    def publish_gamma(self, row) -> None:
        pass

    def query_gamma_rows(self, timeout: float) -> dict:
        return {}


def test_records_that_never_come_cost_one_bounded_wait(caplog):
    cfg = parse_comms({"period": 0.1, "latency": 0.0})
    form = Formation(1, cfg, [1, 2], _SilentBus(), DT, logging.getLogger("t13"),
                     fleet_known=True, link_wait=0.3)
    told = []
    form.notify = told.append
    form.configure({2: 1.0}, 2.0, 1.0)
    form.rx_due = 0  # the plant's first state: nothing sent yet
    t0 = time.monotonic()
    with caplog.at_level(logging.WARNING, logger="t13"):
        for k in range(100):  # 1 s of simulated time; the plant said 3 records were sent
            form.rx_due = 3
            u_c, _ = form.step(k * DT, 0.0, 2.0, ORIGIN)
            assert u_c == 2.0  # no neighbour heard: u_c = u_d
    waited = time.monotonic() - t0
    assert form.gave_up == 1
    assert 0.3 <= waited < 1.0, waited  # once, not once per step
    assert "may differ" in caplog.text and any("may differ" in m for m in told)
    form.rx_due = 4  # the medium sent one more: owed again
    assert form.modem is not None and form.modem.owed()
    form.rx_due = 2  # a new plant (or this modem restarted): what came before is not owed
    assert not form.modem.owed()


# -- end to end ----------------------------------------------------------------------------
BURSTY = {"period": 0.5, "latency": "range", "airtime": 0.05,
          "loss": {"model": "gilbert-elliott", "p_gb": 0.1, "p_bg": 0.3, "loss_good": 0.05,
                   "loss_bad": 0.8}, "seed": 3}


PACED_DURATION = 20.0  # simulated s of the paced runs


def _scenario(tmp: Path, comms: dict, **extra: object) -> Path:
    data = yaml.safe_load((SCENARIOS / "paper-fig3.4.yaml").read_text())
    data["name"] = "bursty-range"
    data["comms"] = comms
    data.update(extra)
    path = tmp / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _without_wall_columns(path: Path, t_max: float) -> list[dict[str, str]]:
    """The rows of a telemetry.csv up to simulated time ``t_max``, without the wall-clock
    columns (their names contain 'wall')."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    assert rows and "wall_s" in rows[0]  # the wall clock is there, and only it may differ
    return [{k: v for k, v in r.items() if "wall" not in k} for r in rows
            if float(r["t_s"]) <= t_max]


def _assert_same_telemetry(fast: Path, paced: Path, lossy: bool) -> None:
    """The first 19.5 s of the two runs' telemetry.csv are identical (a run's last instants
    depend on where it ends, so the longer run's are left out), the link carried samples and
    none was handed over late, and no autopilot said the run may differ."""
    rows = _without_wall_columns(fast / "telemetry.csv", PACED_DURATION - 0.5)
    assert len(rows) >= 3 * 190  # 10 Hz, three vehicles, 19.5 s
    assert rows == _without_wall_columns(paced / "telemetry.csv", PACED_DURATION - 0.5)
    last = {int(r["sysid"]): r for r in rows}
    assert all(float(r["lnk_rx"]) > 0 and float(r["lnk_late"]) == 0 for r in last.values())
    if lossy:
        assert sum(float(r["lnk_lost"]) for r in last.values()) > 0
    for run in (fast, paced):
        logs = "".join(p.read_text() for p in run.glob("autopilot-*.log"))
        assert "may differ" not in logs
    assert math.isfinite(float(rows[-1]["u_c_m_s"]))


PACED = ["--duration", f"{PACED_DURATION:g}", "--max-speed", "4", "--no-pin"]


def _fast_and_paced(tmp: Path, scenario: Path) -> tuple[Path, Path]:
    """The run folders of a 20 s run at full speed and pinned and of one paced (PACED)."""
    fast, *_ = run_mission(tmp / "fast", scenario, extra=["--duration", f"{PACED_DURATION:g}"])
    paced, *_ = run_mission(tmp / "paced", scenario, extra=PACED)
    return fast, paced


@pytest.mark.e2e
@pytest.mark.timeout(400)
@pytest.mark.xdist_group("paper_run")
def test_paper_run_paced_gives_the_same_telemetry(tmp_path, paper_run):
    """The paper's scenario: the shared run (tests/conftest.py: full speed, pinned) and a
    20 s run paced at 4 x real time, unpinned."""
    paced, *_ = run_mission(tmp_path / "paced", SCENARIOS / "paper-fig3.4.yaml", extra=PACED)
    _assert_same_telemetry(paper_run.out, paced, lossy=False)


@pytest.mark.e2e
@pytest.mark.timeout(400)
def test_bursty_link_paced_gives_the_same_telemetry(tmp_path):
    """The paper's scenario over a bursty lossy link with range-dependent latency: a 20 s
    run at full speed and pinned, and one paced at 4 x real time, unpinned."""
    scenario = _scenario(tmp_path, BURSTY)
    fast, paced = _fast_and_paced(tmp_path, scenario)
    _assert_same_telemetry(fast, paced, lossy=True)


@pytest.mark.e2e
@pytest.mark.timeout(400)
def test_ins_with_usbl_fixes_paced_gives_the_same_telemetry(tmp_path):
    """navigation: ins: low-cost sensors with their noise, USBL fixes every 5 s over
    the bursty link; 20 s at full speed and paced: the sensors' draws, the fixes' arrivals and
    the filter are functions of the scenario and its seed, and so are the truth columns."""
    scenario = _scenario(tmp_path, BURSTY, navigation="ins", seabed={"depth": 90.0},
                         sensors={"preset": "low-cost", "seed": 4,
                                  "usbl": {"station": [0.0, 300.0, 2.0], "period": 5.0}})
    fast, paced = _fast_and_paced(tmp_path, scenario)
    _assert_same_telemetry(fast, paced, lossy=True)
    rows = _without_wall_columns(fast / "telemetry.csv", PACED_DURATION - 0.5)
    assert any(abs(float(r["nav_err_e_m"])) > 1e-3 for r in rows)  # not the ideal solution


@pytest.mark.e2e
@pytest.mark.timeout(400)
def test_sensor_noise_paced_gives_the_same_telemetry(tmp_path):
    """The paper's scenario with the plant's sensor noise on: the noise of an instant is drawn
    once (plant_sim.world), however often the held t = 0 state is sent while the vehicles arm,
    so the full-speed and the paced run see the same noise."""
    scenario = _scenario(tmp_path, {"period": 0.1, "latency": 0.0},
                         sensors={"noise": True, "seed": 4})
    fast, paced = _fast_and_paced(tmp_path, scenario)
    _assert_same_telemetry(fast, paced, lossy=False)


@pytest.mark.e2e
@pytest.mark.timeout(400)
@pytest.mark.xdist_group("paper_run")
def test_a_stall_that_makes_the_plant_resend_gives_the_same_telemetry(tmp_path, paper_run):
    """Autopilot 2 stopped (SIGSTOP) for 0.6 s mid-run: longer than the plant's resend period
    (plant_sim.server.LOCKSTEP_RESEND, 0.2 s), shorter than DEAD_AFTER, so the plant sends the
    state of that step again to every vehicle, also to those that answered, and the run goes
    on in lockstep. The telemetry is still the shared full-speed run's."""
    from plant_sim.server import DEAD_AFTER, LOCKSTEP_RESEND

    stall = 3 * LOCKSTEP_RESEND
    assert stall < DEAD_AFTER
    proc, out = start_mission(tmp_path / "stalled", SCENARIOS / "paper-fig3.4.yaml", PACED)
    try:
        plant_log = out / "plant.log"
        assert wait_for(lambda: plant_log.exists() and "clock started" in plant_log.read_text(),
                        120.0), "the clock never started"
        time.sleep(1.0)  # a few simulated seconds in (paced at 4 x real time)
        pid = autopilot_pid(proc, 2, "paper-fig3.4")
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(stall)
        finally:
            os.kill(pid, signal.SIGCONT)
    except BaseException:
        proc.kill()
        raise
    stalled, *_ = finish_mission(proc, out)
    stats = json.loads(plant_log.read_text().split(" stats ", 1)[1].splitlines()[0])
    assert stats["wall_s"] > PACED_DURATION / 4 + 0.5 * stall  # the stall did hold the clock
    _assert_same_telemetry(paper_run.out, stalled, lossy=False)
