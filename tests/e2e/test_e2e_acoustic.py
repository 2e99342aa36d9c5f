"""End to end over the acoustic channel: real plant, autopilots and mission.py over
Zenoh, three vehicles holding an equilateral triangle of side D (start in formation, so every
link keeps its range). TDMA: the measured delivery ratio of every receiver matches 1 - PER(D)
within binomial error, and no frame collides or meets a transmitting modem. ALOHA: the measured
half-duplex and collision rates match the rates derived in tests.helpers.aloha on the control
grid, and the SNR losses the PER of the frames left. The loop runs at tests.helpers.e2e.LEAN_RATE
(50 Hz: the channel is under test, not the rate), and the derivation takes that grid's step."""

from __future__ import annotations

import json
import math

from comms.acoustic.physics import LinkBudget, airtime_s
from comms.config import parse_comms
from tests.helpers.aloha import aloha_loss_rates
from tests.helpers.e2e import LEAN_RATE, run_mission

D = 1400.0  # m, PER 0.56 at SL 130 dB (AWGN)
SIGMAS = 4.0


def triangle_scenario(mac: str, period: float, duration: float) -> dict:
    half, depth = D / 2.0, D * math.sqrt(3.0) / 2.0
    offsets = {1: (0.0, -half), 2: (0.0, half), 3: (depth, 0.0)}
    return {
        "name": f"acoustic-e2e-{mac}",
        "duration": duration,
        "control_rate": LEAN_RATE,
        "path": [[0.0, 0.0, 50.0], [3000.0, 0.0, 50.0]],
        "speed": 2.0,
        "formation": {"links": [[1, 2, 4.0], [1, 3, 4.0], [2, 3, 4.0]]},
        "vehicles": [{"id": i, "offset": [x, y, 0.0],
                      "start": {"along": x, "cross_track": [0.0, 0.0], "u": 2.0}}
                     for i, (x, y) in offsets.items()],
        "comms": {"period": period, "mac": mac, "max_range": 1500.0, "seed": 3,
                  "loss": {"model": "acoustic", "source_level_db": 130.0}},
    }


def measured(out) -> dict[str, float]:
    summary = json.loads((out / "summary.json").read_text())
    total = {"rx": 0.0, "snr": 0.0, "col": 0.0, "hd": 0.0, "oor": 0.0, "lost": 0.0}
    for vehicle in summary["vehicles"].values():
        link = vehicle["link"]
        for name in total:
            total[name] += link[f"lnk_{name}"]
    assert summary["link"]["lost_by_cause"]["collision"] == total["col"]
    return total


def binomial_ok(k: float, n: float, p: float) -> bool:
    return abs(k / n - p) <= SIGMAS * math.sqrt(p * (1 - p) / n) + 1.0 / n


def test_tdma_delivery_matches_per_and_nothing_collides(tmp_path):
    sc = triangle_scenario("tdma", 4.0, 250.0)
    cfg = parse_comms(sc["comms"])
    per = LinkBudget.at(cfg.loss.acoustic, D).per
    out, _, _ = run_mission(tmp_path, sc)
    m = measured(out)
    n = m["rx"] + m["lost"]
    print(f"TDMA D={D:g} m: delivered {m['rx']:g}/{n:g} = {m['rx'] / n:.3f}, 1 - PER = "
          f"{1 - per:.3f}; collisions {m['col']:g}, half-duplex {m['hd']:g}")
    assert n >= 300  # ~62 broadcasts per vehicle, heard by two
    assert m["col"] == m["hd"] == m["oor"] == 0
    assert m["lost"] == m["snr"]
    assert binomial_ok(m["rx"], n, 1.0 - per), (m, per)


def test_aloha_collisions_match_the_derived_rate(tmp_path):
    sc = triangle_scenario("aloha", 1.0, 200.0)
    cfg = parse_comms(sc["comms"])
    acoustic = cfg.loss.acoustic
    per = LinkBudget.at(acoustic, D).per
    delay = D / acoustic.sound_speed_m_s
    p_hd, p_col = aloha_loss_rates(airtime_s(acoustic), 1.0, 3, step=1.0 / LEAN_RATE, delay=delay)
    out, _, _ = run_mission(tmp_path, sc)
    m = measured(out)
    n = m["rx"] + m["lost"]
    print(f"ALOHA D={D:g} m: half-duplex {m['hd']:g}/{n:g} = {m['hd'] / n:.3f} (derived "
          f"{p_hd:.3f}), collisions {m['col'] / n:.3f} (derived {p_col:.3f}), SNR "
          f"{m['snr'] / (m['rx'] + m['snr']):.3f} of the rest (PER {per:.3f})")
    assert n >= 1000
    assert m["oor"] == 0
    assert binomial_ok(m["hd"], n, p_hd), (m, p_hd)
    assert binomial_ok(m["col"], n, p_col), (m, p_col)
    survivors = m["rx"] + m["snr"]  # frames the medium let through, then the SNR's draw
    assert binomial_ok(m["snr"], survivors, per), (m, per)
