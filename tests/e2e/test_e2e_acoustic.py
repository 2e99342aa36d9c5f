"""End to end over the acoustic channel: real plant, autopilots and mission.py over
Zenoh, three vehicles holding an equilateral triangle of side D (start in formation, so every
link keeps its range). TDMA: the measured delivery ratio of every receiver matches 1 - PER(D)
within binomial error, and no frame collides or meets a transmitting modem. ALOHA: the measured
half-duplex and collision rates match the analytic rates of tests.helpers.aloha on the control
grid, and the SNR losses the PER of the frames left. The loop runs at tests.helpers.e2e.LEAN_RATE
(50 Hz: the channel is under test, not the rate), and the derivation takes that grid's step.

The expected figures do not come from the code under test: PER(D) is the link budget written
out below from its sources (:func:`per_from_the_textbook`), checked against a hand computation,
and comms.acoustic's LinkBudget must agree with it before a run starts."""

from __future__ import annotations

import json
import math

import pytest

from comms.acoustic.physics import LinkBudget
from comms.config import parse_comms
from tests.helpers.aloha import aloha_loss_rates
from tests.helpers.e2e import LEAN_RATE, run_mission

D = 1400.0  # m
SIGMAS = 4.0
# The channel, every value stated (comms.loss.model: acoustic): a 25 kHz modem, BPSK, AWGN.
CHANNEL = {"frequency_khz": 25.0, "source_level_db": 130.0, "bandwidth_khz": 5.0,
           "bitrate": 1000.0, "frame_bits": 256, "preamble": 0.0, "spreading": 1.5,
           "shipping": 0.5, "wind": 5.0, "fading": "none", "sound_speed": 1500.0}
AIRTIME = 256 / 1000.0  # s: frame_bits / bitrate + preamble
DELAY = D / 1500.0  # s: range / sound speed


def per_from_the_textbook(d: float) -> dict[str, float]:
    """The link budget of CHANNEL at range d (m), from the sources, not from comms.acoustic.

    Thorp's absorption (Urick, Principles of Underwater Sound, 3rd ed. 1983; Stojanovic 2007,
    eq. 3), f in kHz: alpha = 0.11 f^2/(1+f^2) + 44 f^2/(4100+f^2) + 2.75e-4 f^2 + 0.003 dB/km.
    Transmission loss (Stojanovic 2007, eq. 1-2): TL = k 10 log10(d / 1 m) + alpha d / 1000 m.
    Ambient noise (Coates 1990 as in Stojanovic 2007, eq. 6-7), dB re 1 uPa^2/Hz: turbulence
    17 - 30 log f; shipping 40 + 20 (s - 0.5) + 26 log f - 60 log(f + 0.03); wind
    50 + 7.5 sqrt(w) + 20 log f - 40 log(f + 0.4); thermal -15 + 20 log f; summed in power.
    Passive sonar equation: SNR = SL - TL - (N + 10 log10 B). Eb/N0 = SNR B / R. Coherent BPSK
    in AWGN (Proakis, Digital Communications, 5.2.7): BER = Q(sqrt(2 Eb/N0)) =
    0.5 erfc(sqrt(Eb/N0)). n independent bits: PER = 1 - (1 - BER)^n.
    """
    c = CHANNEL
    f = c["frequency_khz"]
    alpha = 0.11 * f**2 / (1 + f**2) + 44 * f**2 / (4100 + f**2) + 2.75e-4 * f**2 + 0.003
    tl = c["spreading"] * 10 * math.log10(d) + alpha * d / 1000
    lg = math.log10
    spectra = (17 - 30 * lg(f),
               40 + 20 * (c["shipping"] - 0.5) + 26 * lg(f) - 60 * lg(f + 0.03),
               50 + 7.5 * math.sqrt(c["wind"]) + 20 * lg(f) - 40 * lg(f + 0.4),
               -15 + 20 * lg(f))
    noise = 10 * lg(sum(10 ** (n / 10) for n in spectra))
    band = c["bandwidth_khz"] * 1000
    snr = c["source_level_db"] - tl - (noise + 10 * lg(band))
    ebn0 = 10 ** (snr / 10) * band / c["bitrate"]
    ber = 0.5 * math.erfc(math.sqrt(ebn0))
    return {"absorption_db_km": alpha, "tl_db": tl, "noise_db_hz": noise, "snr_db": snr,
            "ber": ber, "per": 1 - (1 - ber) ** c["frame_bits"]}


def expected_per(cfg) -> float:
    """PER(D): the textbook's, after checking it against the hand computation and the
    project's link budget against it."""
    book = per_from_the_textbook(D)
    # By hand at f = 25 kHz, d = 1400 m: alpha = 0.1098 + 5.8201 + 0.1719 + 0.003 = 6.105 dB/km;
    # TL = 15 log10(1400) + 1.4 x 6.105 = 47.19 + 8.55 = 55.74 dB; N: turbulence -24.9, shipping
    # -7.6, wind 38.5, thermal 13.0 dB -> 38.55 dB; SNR = 130 - 55.74 - (38.55 + 36.99) =
    # -1.28 dB; Eb/N0 = 0.745 x 5 = 3.73 (5.71 dB); BER = 0.5 erfc(sqrt(3.73) = 1.930) =
    # 0.5 x 6.33e-3 (erfc tables) = 3.17e-3; PER = 1 - (1 - 3.17e-3)^256 = 1 - e^-0.812 = 0.556.
    hand = {"absorption_db_km": (6.105, 5e-4), "tl_db": (55.74, 5e-3), "noise_db_hz": (38.55, 5e-3),
            "snr_db": (-1.28, 5e-3), "ber": (3.17e-3, 5e-6), "per": (0.556, 5e-4)}
    for name, (value, last_digit) in hand.items():  # to the digits written
        assert book[name] == pytest.approx(value, abs=last_digit), name
    budget = LinkBudget.at(cfg.loss.acoustic, D)
    for name, value in book.items():
        assert getattr(budget, name) == pytest.approx(value, rel=1e-9), name
    assert (budget.delay_s, budget.airtime_s) == pytest.approx((DELAY, AIRTIME))
    return book["per"]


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
                  "loss": {"model": "acoustic", **CHANNEL}},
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
    per = expected_per(parse_comms(sc["comms"]))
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
    per = expected_per(parse_comms(sc["comms"]))
    p_hd, p_col = aloha_loss_rates(AIRTIME, 1.0, 3, step=1.0 / LEAN_RATE, delay=DELAY)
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
