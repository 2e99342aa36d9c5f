"""The acoustic channel from physics: formulas against worked values, the
configuration, the link-budget command, and the channel driven over many packets in one process
(delivery ratio = 1 - PER within binomial error; ALOHA's half-duplex and collision rates as
derived in comms.acoustic.mac; none with sized TDMA)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from comms.acoustic.mac import Frame, Medium, check_tdma
from comms.acoustic.physics import (
    LinkBudget,
    absorption_db_km,
    ber_bpsk,
    mackenzie_sound_speed,
    noise_components_db,
    noise_psd_db,
    per_from_ber,
    reach_m,
    snr_db,
    transmission_loss_db,
)
from comms.config import AcousticConfig, ConfigError, parse_comms
from comms.medium import Medium as FleetMedium
from comms.schedule import AlohaSchedule
from tests.helpers.aloha import aloha_loss_rates, aloha_overlap_probability
from tests.helpers.medium import FleetOnMedium


def acoustic(**keys) -> dict:
    return {"model": "acoustic", **keys}


# -- formulas against worked values -----------------------------------------------------------
def test_thorp_absorption_worked_values():
    # 0.11*625/626 + 44*625/4725 + 2.75e-4*625 + 0.003 = 0.10982 + 5.82011 + 0.17188 + 0.003
    assert absorption_db_km(25.0) == pytest.approx(6.105, abs=5e-4)
    assert round(absorption_db_km(25.0), 2) == 6.10
    # Low-frequency form below 0.4 kHz: 0.002 + 0.11 f^2/(1 + f^2) + 0.011 f^2
    f = 0.2
    assert absorption_db_km(f) == pytest.approx(0.002 + 0.11 * 0.04 / 1.04 + 0.011 * 0.04)
    assert absorption_db_km(0.4) == pytest.approx(
        0.11 * 0.16 / 1.16 + 44 * 0.16 / 4100.16 + 2.75e-4 * 0.16 + 0.003)
    # alpha grows with f over the band of acoustic modems
    assert absorption_db_km(10) < absorption_db_km(25) < absorption_db_km(70)


def test_transmission_loss_worked_value():
    # 1.5 * 10 log10(2000) + 2 km * 6.105 dB/km = 49.515 + 12.210
    assert transmission_loss_db(2000.0, 25.0, 1.5) == pytest.approx(61.73, abs=0.005)
    assert round(transmission_loss_db(2000.0, 25.0, 1.5), 1) == 61.7
    assert transmission_loss_db(1000.0, 25.0, 2.0) == pytest.approx(60.0 + 6.105, abs=1e-3)


def test_noise_worked_value_and_components():
    n = noise_components_db(25.0, 0.5, 5.0)
    assert n["turbulence"] == pytest.approx(17 - 30 * math.log10(25))
    assert n["wind"] == pytest.approx(50 + 7.5 * math.sqrt(5) + 20 * math.log10(25)
                                      - 40 * math.log10(25.4))
    assert n["thermal"] == pytest.approx(-15 + 20 * math.log10(25))
    total = noise_psd_db(25.0, 0.5, 5.0)
    assert total == pytest.approx(38.548, abs=1e-3)
    assert round(total, 1) == 38.5
    # Sum in power: above the largest component, and below it + 10 log10(4)
    assert max(n.values()) < total < max(n.values()) + 10 * math.log10(4)
    # More ships, more wind: more noise
    assert noise_psd_db(1.0, 1.0, 5.0) > noise_psd_db(1.0, 0.0, 5.0)
    assert noise_psd_db(25.0, 0.5, 15.0) > total


def test_snr_worked_value():
    tl = transmission_loss_db(2000.0, 25.0, 1.5)
    snr = snr_db(160.0, tl, noise_psd_db(25.0, 0.5, 5.0), 5000.0)
    assert snr == pytest.approx(22.74, abs=0.005)
    assert round(snr, 1) == 22.7
    budget = LinkBudget.at(AcousticConfig(), 2000.0)  # the defaults are the worked example
    assert budget.snr_db == pytest.approx(snr)
    assert budget.ebn0_db == pytest.approx(snr + 10 * math.log10(5000 / 1000))
    assert budget.delay_s == pytest.approx(2000 / 1500)


def test_bpsk_ber_and_per():
    # BPSK reaches 1e-5 at Eb/N0 = 9.59 dB (Proakis table)
    assert ber_bpsk(10 ** 0.959) == pytest.approx(1.0e-5, rel=0.03)
    assert ber_bpsk(0.0) == 0.5
    assert ber_bpsk(10.0, "rayleigh") == pytest.approx(0.5 * (1 - math.sqrt(10 / 11)))
    # Rayleigh fading costs far more than AWGN at the same mean Eb/N0
    assert ber_bpsk(100.0, "rayleigh") > 1e3 * ber_bpsk(100.0)
    with pytest.raises(ValueError):
        ber_bpsk(1.0, "rician")
    assert per_from_ber(1e-3, 256) == pytest.approx(1 - (1 - 1e-3) ** 256)
    assert per_from_ber(1e-12, 256) == pytest.approx(256e-12, rel=1e-6)  # no cancellation
    assert per_from_ber(0.0, 256) == 0.0 and per_from_ber(1.0, 8) == 1.0


def test_mackenzie_sound_speed():
    # 1448.96 + 4.591*10 - 5.304e-2*100 + 2.374e-4*1000 at S = 35, D = 0
    assert mackenzie_sound_speed(10.0, 35.0, 0.0) == pytest.approx(1489.80, abs=0.01)
    assert mackenzie_sound_speed(10.0, 35.0, 1000.0) > mackenzie_sound_speed(10.0, 35.0, 0.0)


def test_reach_is_where_per_saturates():
    cfg = AcousticConfig()
    r = reach_m(cfg)
    assert LinkBudget.at(cfg, r - 2).per <= 1 - 1e-6 < LinkBudget.at(cfg, r).per
    assert reach_m(AcousticConfig(source_level_db=170.0)) > r


# -- configuration -------------------------------------------------------------------------
def test_acoustic_config_defaults_round_trip_and_latency():
    cfg = parse_comms({"loss": acoustic(), "period": 20.0})
    assert cfg.loss.acoustic == AcousticConfig()
    assert cfg.range_latency and cfg.mac == "tdma" and cfg.guard == 0.02
    assert parse_comms(cfg.as_dict()) == cfg
    m = parse_comms({"loss": acoustic(sound_speed={"temperature": 10, "depth": 0})})
    assert m.loss.acoustic.sound_speed_m_s == pytest.approx(1489.80, abs=0.01)
    assert parse_comms(m.as_dict()) == m
    assert parse_comms({"mac": "aloha"}).mac == "aloha"


@pytest.mark.parametrize(("section", "key"), [
    ({"loss": acoustic(frequency_khz=0)}, "comms.loss.frequency_khz"),
    ({"loss": acoustic(shipping=1.5)}, "comms.loss.shipping"),
    ({"loss": acoustic(frame_bits=2.5)}, "comms.loss.frame_bits"),
    ({"loss": acoustic(fading="rician")}, "comms.loss.fading"),
    ({"loss": acoustic(sound_speed=300)}, "comms.loss.sound_speed"),
    ({"loss": acoustic(sound_speed={"salinity": 35})}, "comms.loss.sound_speed.temperature"),
    ({"loss": acoustic(p=0.1)}, "comms.loss.p"),
    ({"loss": {"model": "bernoulli", "p": 0.1, "bitrate": 100}}, "comms.loss.bitrate"),
    ({"loss": acoustic(), "latency": 0.5}, "comms.latency"),
    ({"loss": acoustic(), "latency": "range", "airtime": 0.1}, "comms.airtime"),
    ({"mac": "csma"}, "comms.mac"),
    ({"guard": -1}, "comms.guard"),
])
def test_acoustic_config_errors_name_the_key(section, key):
    with pytest.raises(ConfigError) as e:
        parse_comms(section)
    assert e.value.key == key


def test_tdma_slot_checked_against_airtime_delay_and_guard():
    # 3 vehicles, max_range 1500 m: slot >= 0.256 + 1.0 + 0.02 s -> period >= 3.828 s
    ok = parse_comms({"loss": acoustic(), "period": 3.9, "max_range": 1500.0})
    check_tdma(ok, 3)
    short = parse_comms({"loss": acoustic(), "period": 3.7, "max_range": 1500.0})
    with pytest.raises(ConfigError, match="TDMA slot") as e:
        check_tdma(short, 3)
    assert e.value.key == "comms.period"
    check_tdma(parse_comms({**{"loss": acoustic()}, "period": 3.7, "max_range": 1500.0,
                            "mac": "aloha"}), 3)  # ALOHA has no slots
    # Without max_range the reach of the link budget bounds the delay
    with pytest.raises(ConfigError, match="max_range 5581"):
        check_tdma(parse_comms({"loss": acoustic(), "period": 10.0}), 3)


# -- the link-budget command ---------------------------------------------------------------
def test_cli_prints_one_json_object_per_range():
    out = subprocess.run([sys.executable, "-m", "comms.acoustic", "--range", "50,2000,5000"],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    rows = [json.loads(line) for line in out.splitlines()]
    assert [r["range_m"] for r in rows] == [50.0, 2000.0, 5000.0]
    keys = {"range_m", "absorption_db_km", "tl_db", "noise_db_hz", "snr_db", "ber", "per",
            "delay_s"}
    assert all(keys <= set(r) for r in rows)
    assert rows[1]["snr_db"] == pytest.approx(22.74, abs=0.01)
    assert rows[0]["per"] < rows[2]["per"] < 1.0
    rayleigh = subprocess.run(
        [sys.executable, "-m", "comms.acoustic", "--range", "2000", "--fading", "rayleigh",
         "--source-level-db", "150", "--sound-speed", "1480"],
        capture_output=True, text=True, timeout=60, check=True).stdout
    r = json.loads(rayleigh)
    assert r["snr_db"] == pytest.approx(12.74, abs=0.01) and r["delay_s"] == pytest.approx(
        2000 / 1480)
    assert r["per"] > rows[1]["per"]


def test_cli_rejects_bad_values_with_the_reason():
    bad = subprocess.run([sys.executable, "-m", "comms.acoustic", "--range", "100",
                          "--shipping", "3"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "shipping: must be in [0, 1]" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "comms.acoustic", "--range", "-5"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "> 0 m" in bad.stderr


# -- MAC and medium ------------------------------------------------------------------------
def test_aloha_one_broadcast_per_period_at_a_random_phase():
    s = AlohaSchedule(1.0, seed=3, sender=2)
    fired = [k * 0.01 for k in range(100_000) if s.due(k * 0.01)]
    assert len(fired) == 1000
    periods = [math.floor(t - 1e-9) for t in fired]
    assert periods == list(range(1000))  # exactly one per period
    phases = [t - math.floor(t - 1e-9) for t in fired]
    assert 0.45 < sum(phases) / len(phases) < 0.55  # uniform phase: mean 1/2
    again = AlohaSchedule(1.0, seed=3, sender=2)
    assert [k * 0.01 for k in range(100_000) if again.due(k * 0.01)] == fired
    other = AlohaSchedule(1.0, seed=3, sender=1)
    assert [k * 0.01 for k in range(100_000) if other.due(k * 0.01)] != fired


def test_overlap_probability_formula():
    t, p = 0.25, 1.0
    # equal delays: 1 - (1 - T/L)^2, L = P - T
    assert aloha_overlap_probability(t, p) == pytest.approx(1 - (1 - t / 0.75) ** 2, abs=1e-6)
    # delays spread uniformly over the period: 2T/P - T^3 / (6 P L^2)
    spread = [aloha_overlap_probability(t, p, shift=s) for s in np.arange(100) / 100]
    assert np.mean(spread) == pytest.approx(2 * t / p - t ** 3 / (6 * p * 0.75 ** 2), abs=1e-4)
    # on a step grid the sums tend to the continuous value as the step shrinks
    for shift in (0.0, 0.0123, 0.5):
        exact = aloha_overlap_probability(t, p, shift=shift)
        assert aloha_overlap_probability(t, p, 1e-3, shift) == pytest.approx(exact, abs=2e-3)
    # Monte Carlo of the schedule's law, with a delay difference
    rng = np.random.default_rng(5)
    a = rng.random(200_000) * 0.75
    hit = np.zeros(a.size, bool)
    for m in (-1, 0, 1, 2):
        hit |= np.abs(m + rng.random(a.size) * 0.75 - a - 0.3) < t
    assert hit.mean() == pytest.approx(aloha_overlap_probability(t, p, shift=0.3), abs=5e-3)
    hd, col = aloha_loss_rates(0.25, 1.0, 3)
    assert col == pytest.approx((1 - hd) * hd)
    assert aloha_loss_rates(0.25, 1.0, 2)[1] == 0.0


def test_medium_half_duplex_collision_and_capture():
    m = Medium(airtime=0.2, capture_db=None)
    near = Frame(2, 0.0, 1.00, 1.20, -30.0)
    far = Frame(3, 0.3, 1.15, 1.35, -50.0)
    alone = Frame(2, 5.0, 6.0, 6.2, -30.0)
    for f in (near, far, alone):
        m.heard(f)
    assert m.fate(near) == "collision" and m.fate(far) == "collision"
    assert m.fate(alone) is None
    m.transmitted(6.1)
    assert m.fate(alone) == "half_duplex"
    capture = Medium(airtime=0.2, capture_db=10.0)
    for f in (near, far):
        capture.heard(f)
    assert capture.fate(near) is None and capture.fate(far) == "collision"
    # touching frames do not overlap
    assert Medium(0.2, None).fate(Frame(2, 0, 1.2, 1.4, 0)) is None


# -- the channel driven over many packets ---------------------------------------------------
def drive(section: dict, positions: dict[int, tuple[float, float, float]], periods: int,
          step: float) -> FleetOnMedium:
    """Every vehicle's modem transmits at its slot and takes its deliveries at each step, at
    fixed true positions, on one medium in one process."""
    cfg = parse_comms(section)
    fleet = FleetOnMedium(cfg, sorted(positions), step)
    fleet.run(round(periods * cfg.period / step), positions)
    return fleet


def binomial_ok(k: int, n: int, p: float, sigmas: float = 4.0) -> bool:
    return abs(k / n - p) <= sigmas * math.sqrt(p * (1 - p) / n) + 1.0 / n


def link_counts(fleet: FleetOnMedium, t: float) -> dict[str, int]:
    return fleet.counts(t)


@pytest.mark.parametrize(("fading", "d"), [("none", 1400.0), ("rayleigh", 400.0)])
def test_delivery_ratio_matches_one_minus_per(fading, d):
    # Two vehicles d apart at SL 130 dB: PER 0.56 (AWGN, 1400 m) / 0.47 (Rayleigh, 400 m).
    loss = acoustic(source_level_db=130.0, fading=fading)
    positions = {1: (0.0, 0.0, 50.0), 2: (d, 0.0, 50.0)}
    section = {"loss": loss, "period": 4.0, "max_range": 1500.0}
    per = LinkBudget.at(parse_comms(section).loss.acoustic, d).per
    assert 0.3 < per < 0.9
    channels = drive(section, positions, periods=1500, step=0.05)
    c = link_counts(channels, 6000.0)
    n = c["delivered"] + c["lost"]
    assert c["collision"] == c["half_duplex"] == 0  # TDMA sized: frames never overlap
    assert n >= 2 * 1499
    assert binomial_ok(c["delivered"], n, 1.0 - per), (c, per)


def test_tdma_no_collisions_aloha_collides_at_the_derived_rate():
    # Equilateral triangle of 100 m (PER 0): only the MAC loses frames. T = 0.21 s, P = 1 s,
    # step h = 0.02 s (comms.acoustic.mac: q0 = 1 - (1 - T/(P - T))^2 with equal delays).
    loss = acoustic(frame_bits=210)
    d = 100.0
    positions = {1: (0.0, 0.0, 50.0), 2: (d, 0.0, 50.0), 3: (d / 2, d * math.sqrt(3) / 2, 50.0)}
    base = {"loss": loss, "period": 1.0, "max_range": 150.0}
    tdma = link_counts(drive(base, positions, periods=400, step=0.02), 400.0)
    assert tdma["collision"] == tdma["half_duplex"] == tdma["lost"] == 0
    assert tdma["delivered"] >= 6 * 399

    aloha = link_counts(drive({**base, "mac": "aloha"}, positions, periods=2000, step=0.02),
                        2000.0)
    n = sum(aloha[k] for k in ("delivered", "lost", "collision", "half_duplex"))
    assert aloha["lost"] == aloha["out_of_range"] == 0
    p_hd, p_col = aloha_loss_rates(0.21, 1.0, 3, step=0.02, delay=d / 1500.0)
    q0 = 1 - (1 - 0.21 / 0.79) ** 2  # equal delays, continuous phases: 0.4611
    assert p_hd == pytest.approx(q0, abs=0.01)
    assert p_col == pytest.approx((1 - p_hd) * q0, abs=0.01)
    assert binomial_ok(aloha["half_duplex"], n, p_hd), (aloha, p_hd)
    assert binomial_ok(aloha["collision"], n, p_col), (aloha, p_col)


def test_collided_frames_still_interfere_and_capture_saves_the_stronger():
    # Vehicle 1 hears 2 (near) and 3 (far) under ALOHA with a 10 dB capture margin: the near
    # link loses (almost) only to half-duplex, the far one also to collisions.
    loss = acoustic(frame_bits=210, capture_db=10.0)
    positions = {1: (0.0, 0.0, 50.0), 2: (20.0, 0.0, 50.0), 3: (400.0, 0.0, 50.0)}
    channels = drive({"loss": loss, "period": 1.0, "max_range": 500.0, "mac": "aloha"},
                     positions, periods=500, step=0.02)
    links = channels.modems[1].stats(500.0).links
    assert links[2]["collision"] == 0 and links[2]["half_duplex"] > 0
    assert links[3]["collision"] > 0.2 * (links[3]["delivered"] + links[3]["collision"])


def test_scenario_load_checks_the_tdma_slots_and_the_channel_too():
    from scenario.loader import load_scenario, parse_scenario
    from tests.helpers.e2e import SCENARIOS

    sc = load_scenario(SCENARIOS / "acoustic-physics.yaml")
    assert sc.comms.loss.acoustic.sound_speed_m_s == pytest.approx(
        mackenzie_sound_speed(10.0, 35.0, 50.0))
    data = yaml.safe_load((SCENARIOS / "acoustic-physics.yaml").read_text())
    data["comms"]["period"] = 3.0  # 1 s slots < 0.256 + 1.0 (1500 m) + 0.02
    with pytest.raises(ConfigError, match="TDMA slot 1 s") as e:
        parse_scenario(data, "short.yaml")
    assert e.value.key == "comms.period"
    data["comms"]["mac"] = "aloha"
    assert parse_scenario(data, "aloha.yaml").comms.mac == "aloha"
    cfg = parse_comms(data["comms"] | {"mac": "tdma"})
    with pytest.raises(ConfigError, match="TDMA slot"):
        FleetMedium(cfg, [1, 2, 3], 0.01)
