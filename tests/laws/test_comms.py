"""Payload, comms config, link models (loss statistics, latency, range), TDMA, channel shell."""

from __future__ import annotations

import math
import pickle
import struct

import numpy as np
import pytest

from comms.config import ConfigError, LinkConfig, LossConfig, parse_comms
from comms.link_model import SOUND_SPEED, BroadcastSchedule, ReceivingLink
from comms.medium import Medium, Relay
from comms.memory_network import MemoryNetwork
from comms.modem import Modem
from comms.payload import SIZE, Record, decode, decode_records, encode, encode_records
from tests.helpers.medium import FleetOnMedium

ORIGIN = (0.0, 0.0, 0.0)


# -- payload ---------------------------------------------------------------------------------
def test_payload_round_trip_and_layout():
    data = encode(7, 123456, -20.25)
    assert len(data) == SIZE == 12  # seq, time, xi: no position side data
    assert struct.unpack("<IIf", data) == (7, 123456, -20.25)
    p = decode(data)
    assert (p.seq, p.t_ms, p.xi) == (7, 123456, -20.25)
    assert p.t == pytest.approx(123.456)
    # float32 rounding of xi stays below 1 mm at 10 km of path
    assert abs(decode(encode(0, 0, 10000.123)).xi - 10000.123) < 1e-3


@pytest.mark.parametrize("data", [b"", bytes(11), bytes(13), bytes(24)])
def test_payload_rejects_wrong_length(data):
    with pytest.raises(ValueError, match="12 bytes"):
        decode(data)


@pytest.mark.parametrize("xi", [math.nan, math.inf, -math.inf])
def test_payload_rejects_non_finite(xi):
    with pytest.raises(ValueError, match="NaN or infinite"):
        decode(struct.pack("<IIf", 1, 2, xi))
    with pytest.raises(ValueError, match="finite"):
        encode(1, 2, xi)


@pytest.mark.parametrize(
    "seq, t_ms, xi", [(-1, 0, 0.0), (2**32, 0, 0.0), (0, -5, 0.0), (0, 0, 1e39)]
)
def test_payload_encode_rejects_out_of_range(seq, t_ms, xi):
    with pytest.raises(ValueError):
        encode(seq, t_ms, xi)


def test_records_round_trip_and_refuse_truncation():
    records = [Record(2, "delivered", 1_230_000, 1.2345, 1.0, encode(3, 1000, 5.0)),
               Record(3, "collision", 1_230_000, math.nan, 1.1, b"")]
    back = decode_records(encode_records(records))
    assert back[0] == records[0] and back[1][:2] == (3, "collision") and math.isnan(back[1][3])
    with pytest.raises(ValueError):
        decode_records(encode_records(records)[:-3])


# -- config ----------------------------------------------------------------------------------
def test_config_defaults():
    for section in (None, {}):
        cfg = parse_comms(section)
        assert cfg == LinkConfig(
            period=0.1,
            latency=0.0,
            airtime=0.0,
            max_range=None,
            loss=LossConfig("none"),
            seed=1,
            timeout=2.0,
        )
    assert parse_comms({"period": 1.0}).timeout == 5.0  # max(5 period, 2)
    ge = parse_comms({"loss": {"model": "gilbert-elliott", "p_gb": 0.1, "p_bg": 0.5}}).loss
    assert (ge.loss_good, ge.loss_bad) == (0.0, 1.0)


@pytest.mark.parametrize(
    "section",
    [
        {},
        {"period": 1.0, "latency": 0.5, "loss": {"model": "bernoulli", "p": 0.3}, "seed": 7},
        {
            "latency": "range",
            "airtime": 0.2,
            "max_range": 2000,
            "loss": {
                "model": "gilbert-elliott",
                "p_gb": 0.05,
                "p_bg": 0.25,
                "loss_good": 0.01,
                "loss_bad": 0.9,
            },
            "timeout": 3.0,
        },
    ],
)
def test_config_resolved_round_trip(section):
    cfg = parse_comms(section)
    assert parse_comms(cfg.as_dict()) == cfg
    assert set(cfg.as_dict()) == {
        "period",
        "latency",
        "airtime",
        "max_range",
        "loss",
        "seed",
        "timeout",
    }


@pytest.mark.parametrize(
    "section, key",
    [
        ([1, 2], "comms"),
        ({"perod": 1.0}, "comms.perod"),
        ({"period": 0}, "comms.period"),
        ({"period": -1.0}, "comms.period"),
        ({"period": "fast"}, "comms.period"),
        ({"period": True}, "comms.period"),
        ({"period": math.inf}, "comms.period"),
        ({"latency": -0.1}, "comms.latency"),
        ({"latency": "far"}, "comms.latency"),
        ({"airtime": -1}, "comms.airtime"),
        ({"airtime": 0.1}, "comms.airtime"),  # only with latency: range
        ({"max_range": 0}, "comms.max_range"),
        ({"max_range": "10 km"}, "comms.max_range"),
        ({"loss": "bernoulli"}, "comms.loss"),
        ({"loss": {"model": "gauss"}}, "comms.loss.model"),
        ({"loss": {"model": "bernoulli"}}, "comms.loss.p"),
        ({"loss": {"model": "bernoulli", "p": 1.5}}, "comms.loss.p"),
        ({"loss": {"model": "bernoulli", "p": 0.1, "p_gb": 0.1}}, "comms.loss.p_gb"),
        ({"loss": {"model": "none", "p": 0.1}}, "comms.loss.p"),
        ({"loss": {"model": "gilbert-elliott", "p_bg": 0.1}}, "comms.loss.p_gb"),
        ({"loss": {"model": "gilbert-elliott", "p_gb": 0.1, "p_bg": -0.1}}, "comms.loss.p_bg"),
        (
            {"loss": {"model": "gilbert-elliott", "p_gb": 0.1, "p_bg": 0.1, "loss_bad": 2}},
            "comms.loss.loss_bad",
        ),
        (
            {"loss": {"model": "gilbert-elliott", "p_gb": 0.1, "p_bg": 0.1, "loss_good": -1}},
            "comms.loss.loss_good",
        ),
        ({"seed": -1}, "comms.seed"),
        ({"seed": 1.5}, "comms.seed"),
        ({"timeout": 0}, "comms.timeout"),
        ({"period": 1.0, "timeout": 0.5}, "comms.timeout"),
    ],
)
def test_config_errors_name_the_key(section, key):
    with pytest.raises(ConfigError) as info:
        parse_comms(section)
    err = info.value
    assert err.key == key
    assert str(err) == f"{key}: {err.problem}"
    assert isinstance(err, ValueError)


def test_config_error_message_and_prefix():
    with pytest.raises(ConfigError, match=r"^comms\.loss\.p: must be in \[0, 1\], got 1\.5$"):
        parse_comms({"loss": {"model": "bernoulli", "p": 1.5}})
    with pytest.raises(ConfigError, match=r"^scenario\.comms\.period: "):
        parse_comms({"period": 0}, prefix="scenario.comms")
    err = pickle.loads(pickle.dumps(ConfigError("a.b", "bad")))
    assert (err.key, err.problem, str(err)) == ("a.b", "bad", "a.b: bad")


# -- link models -----------------------------------------------------------------------------
def _losses(cfg: LinkConfig, n: int, sender: int = 1, receiver: int = 2) -> np.ndarray:
    link = ReceivingLink(cfg, sender, receiver)
    lost = np.array([link.decide(0.1 * k, ORIGIN, ORIGIN) is None for k in range(n)])
    assert link.lost == lost.sum() and link.out_of_range == 0
    return lost


def _bursts(lost: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive losses."""
    edges = np.diff(np.concatenate(([0], lost.astype(int), [0])))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def test_bernoulli_loss_rate_within_sampling_error():
    p, n = 0.3, 20000
    lost = _losses(parse_comms({"loss": {"model": "bernoulli", "p": p}}), n)
    sigma = math.sqrt(p * (1 - p) / n)
    assert abs(lost.mean() - p) < 4 * sigma, (lost.mean(), sigma)


def test_no_loss_model_loses_nothing():
    assert not _losses(parse_comms({}), 1000).any()


def test_gilbert_elliott_stationary_rate_and_burst_length():
    p_gb, p_bg, n = 0.05, 0.25, 40000
    cfg = parse_comms({"loss": {"model": "gilbert-elliott", "p_gb": p_gb, "p_bg": p_bg}})
    lost = _losses(cfg, n)
    pi_b = p_gb / (p_gb + p_bg)
    assert cfg.loss.stationary_bad() == pytest.approx(pi_b)
    # Mean of a two-state chain: variance pi_b pi_g (1 + lam) / (1 - lam) / n, lam = 1 - p_gb - p_bg
    lam = 1 - p_gb - p_bg
    sigma = math.sqrt(pi_b * (1 - pi_b) * (1 + lam) / (1 - lam) / n)
    assert abs(lost.mean() - pi_b) < 4 * sigma, (lost.mean(), pi_b, sigma)
    # With loss_bad = 1, loss_good = 0 a burst is a stay in the bad state: geometric, mean 1/p_bg
    bursts = _bursts(lost)
    sigma_burst = math.sqrt((1 - p_bg) / p_bg**2 / len(bursts))
    assert abs(bursts.mean() - 1 / p_bg) < 4 * sigma_burst, (bursts.mean(), sigma_burst)
    # ... and not what independent losses at the same rate would give (1 / (1 - pi_b) = 1.2)
    assert bursts.mean() > 2.0


def test_gilbert_elliott_partial_loss_rate():
    loss = {
        "model": "gilbert-elliott",
        "p_gb": 0.1,
        "p_bg": 0.3,
        "loss_good": 0.05,
        "loss_bad": 0.7,
    }
    cfg = parse_comms({"loss": loss})
    expected = 0.25 * 0.7 + 0.75 * 0.05  # pi_b = 0.1 / (0.1 + 0.3)
    lost = _losses(cfg, 40000)
    batches = lost.reshape(80, -1).mean(axis=1)  # batch means: the chain forgets in ~3 packets
    sigma = batches.std(ddof=1) / math.sqrt(len(batches))
    assert abs(lost.mean() - expected) < 4 * sigma, (lost.mean(), expected, sigma)


def test_links_reproducible_from_seed_and_independent():
    cfg = parse_comms({"loss": {"model": "bernoulli", "p": 0.5}, "seed": 7})
    n = 4000
    a = _losses(cfg, n, 1, 2)
    assert np.array_equal(a, _losses(cfg, n, 1, 2))  # same seed and link: same fates
    other_seed = _losses(parse_comms({"loss": {"model": "bernoulli", "p": 0.5}, "seed": 8}), n)
    assert not np.array_equal(a, other_seed)
    for sender, receiver in ((2, 1), (1, 3), (3, 2)):
        b = _losses(cfg, n, sender, receiver)
        corr = np.corrcoef(a, b)[0, 1]
        assert abs(corr) < 4 / math.sqrt(n), (sender, receiver, corr)


def test_fixed_latency():
    link = ReceivingLink(parse_comms({"latency": 0.5}), 1, 2)
    d = link.decide(10.0, ORIGIN, (5000.0, 0.0, 0.0))
    assert d is not None and d.due == pytest.approx(10.5)


def test_range_latency_and_airtime():
    link = ReceivingLink(parse_comms({"latency": "range", "airtime": 0.2}), 1, 2)
    d = link.decide(10.0, (0.0, 0.0, 50.0), (900.0, 1200.0, 50.0))  # 1500 m apart
    assert d is not None
    assert d.range == pytest.approx(1500.0)
    assert d.due == pytest.approx(10.0 + 1500.0 / SOUND_SPEED + 0.2)


def test_max_range_counts_out_of_range_not_lost():
    link = ReceivingLink(parse_comms({"max_range": 1000.0}), 1, 2)
    assert link.decide(0.0, ORIGIN, (999.0, 0.0, 0.0)) is not None
    assert link.decide(0.1, ORIGIN, (600.0, 800.0, 1.0)) is None
    assert (link.out_of_range, link.lost) == (1, 0)


def test_out_of_range_does_not_shift_the_loss_draws():
    loss = {"model": "bernoulli", "p": 0.3}
    near = ReceivingLink(parse_comms({"loss": loss}), 1, 2)
    far = ReceivingLink(parse_comms({"loss": loss, "max_range": 100.0}), 1, 2)
    fates = []
    for k in range(200):
        pos = (500.0, 0.0, 0.0) if k % 3 == 0 else ORIGIN  # every third packet out of range
        a, b = near.decide(k, ORIGIN, ORIGIN), far.decide(k, ORIGIN, pos)
        if k % 3:
            fates.append((a is None) == (b is None))
    assert all(fates)


def test_handed_over_counts_late_and_age():
    link = ReceivingLink(parse_comms({"latency": 0.5}), 1, 2)
    d1 = link.decide(1.0, ORIGIN, ORIGIN)
    d2 = link.decide(2.0, ORIGIN, ORIGIN)
    assert not link.handed_over(1.5, d1, tolerance=0.01)
    assert link.handed_over(2.6, d2, tolerance=0.01)
    s = link.stats(3.0)
    assert (s.delivered, s.late, s.lost) == (2, 1, 0)
    assert s.newest_age == pytest.approx(1.0)
    assert ReceivingLink(parse_comms({}), 1, 2).stats(3.0).newest_age is None


# -- TDMA schedule ---------------------------------------------------------------------------
def test_tdma_one_broadcast_per_period_staggered():
    period, n, dt = 1.0, 3, 0.01
    schedules = [BroadcastSchedule(period, k, n) for k in range(n)]
    fired: list[list[float]] = [[] for _ in range(n)]
    t = 0.0
    for _ in range(1000):  # 10 s, t accumulated in floating point as a control loop does
        for k, s in enumerate(schedules):
            if s.due(t):
                fired[k].append(t)
        t += dt
    for k in range(n):
        assert len(fired[k]) == 10
        for m, tf in enumerate(fired[k]):
            slot = m * period + k * period / n
            assert slot - 1e-9 <= tf < slot + dt, (k, m, tf, slot)
    # the three vehicles never broadcast in the same step
    assert len({round(tf, 6) for f in fired for tf in f}) == 30


def test_tdma_missed_slot_fires_once():
    s = BroadcastSchedule(0.1, 0, 1)
    assert s.due(0.0)
    assert s.due(0.55)  # five slots missed: one broadcast, not five
    assert not s.due(0.56)
    assert s.due(0.6)
    with pytest.raises(ValueError):
        BroadcastSchedule(0.1, 3, 3)
    assert BroadcastSchedule.for_fleet(1.0, 7, [9, 7, 3]).offset == pytest.approx(1 / 3)


# -- modem and medium in one process ---------------------------------------------------------
def test_modem_transmits_in_slot_and_the_medium_delivers_after_latency():
    cfg = parse_comms({"period": 1.0, "latency": 0.5})
    fleet = FleetOnMedium(cfg, [1, 2], 0.01)
    got = []
    for k in range(300):
        t = k * 0.01
        got += [(t, s) for s in fleet.step(t, {1: (t, 0.0, 0.0), 2: ORIGIN},
                                           xi=lambda j, t: 100.0 + t if j == 1 else -5.0)[2]]
    m1, m2 = fleet.modems[1], fleet.modems[2]
    assert m1.sent == 3 and m2.sent == 3  # t = 0, 1, 2 and t = 0.5, 1.5, 2.5
    assert [round(t, 2) for t, _ in got] == [0.5, 1.5, 2.5]
    s = got[1][1]
    assert (s.sender, s.seq, s.t, s.late, s.arrival) == (1, 1, 1.0, False, 1.5)
    assert s.xi == pytest.approx(101.0)
    stats = m2.stats(3.0).as_dict()
    assert stats["sent"] == 3
    assert stats["links"][1]["delivered"] == 3 and stats["links"][1]["late"] == 0
    assert stats["links"][1]["newest_age"] == pytest.approx(1.0)


def test_medium_refuses_bad_future_implausible_and_modem_counts_late_never_raises():
    cfg = parse_comms({"latency": 0.2})
    medium = Medium(cfg, [1, 2], 0.01)
    relay = Relay(medium)
    bus = MemoryNetwork().bus(1)
    modem = Modem(cfg, 1, [1, 2], [2], bus, step=0.01)
    pos = {1: ORIGIN, 2: ORIGIN}
    for data in (b"short", struct.pack("<IIf", 0, 0, math.nan),  # what a broken sender sends
                 encode(5, 1000, 2.0),  # sent at 1.0, due at 1.2
                 encode(6, 500_000, 9.0),  # from the future
                 encode(10**6, 1010, 9.0)):  # seq far ahead of its time
        relay.take(2, data, 1.0, pos)
    relay.take(9, encode(0, 1000, 1.0), 1.0, pos)  # not a vehicle of the fleet
    assert medium.unknown_sender == 1
    for t in (1.01, 1.2):
        bus.inbox.extend(relay.step(t, pos).values())
    bus.inbox.append(b"\x02\x00garbage")
    modem.ingest()
    assert modem.received == 5 and modem.bad_batches == 1
    (sample,) = modem.take(1.5)  # taken 0.3 s after due: late
    assert sample.late and sample.seq == 5 and sample.due == pytest.approx(1.2)
    link = modem.stats(1.5).links[2]
    assert (link["bad"], link["future"], link["implausible"], link["late"]) == (2, 1, 1, 1)
    assert modem.rejected == 5


def test_modem_does_not_transmit_non_finite():
    bus = MemoryNetwork().bus(1)
    modem = Modem(parse_comms({}), 1, [1], [], bus)
    assert modem.prepare(0.0, math.nan) is None
    assert modem.unsent == 1 and modem.sent == 0 and bus.published == 0
