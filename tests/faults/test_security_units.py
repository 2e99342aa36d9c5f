"""Unit tests of the pure pieces behind the security cases: MAVLink signing and
per-datagram parsing (comms.mavudp), the linkage rows and their check (comms.payload,
laws.linkage.check_linkage), the medium's drop rules for forged samples
(comms.medium)."""

from __future__ import annotations

import math
import os

import pytest

from comms.config import parse_comms
from comms.mavudp import load_signing_key, new_mavlink, parse_datagram
from comms.medium import Medium, Relay
from comms.memory_network import MemoryNetwork
from comms.modem import Modem
from comms.payload import decode_gamma_row, encode, encode_gamma_row
from laws.linkage import check_linkage

ORIGIN = (0.0, 0.0, 0.0)


def _types(mav, data: bytes) -> list[str]:
    return [m.get_type() for m in parse_datagram(mav, data)]


def test_signing_accepts_fresh_signed_frames_only():
    key = os.urandom(32)
    vehicle = new_mavlink(1, 1, key)
    gcs = new_mavlink(255, 190, key)
    frame = gcs.param_set_encode(1, 1, b"FORM_DY", 5.0, 9).pack(gcs)
    assert _types(vehicle, frame) == ["PARAM_SET"]
    assert _types(vehicle, frame) == ["BAD_DATA"]  # the same frame again: a replay
    plain = new_mavlink(255, 190)
    assert _types(vehicle, plain.param_set_encode(1, 1, b"X", 1, 9).pack(plain)) == ["BAD_DATA"]
    assert _types(vehicle, plain.heartbeat_encode(6, 8, 0, 0, 0).pack(plain)) == ["HEARTBEAT"]
    old = new_mavlink(255, 191, key)
    old.signing.timestamp -= 2 * 60 * 100_000  # a new stream two minutes in the past
    assert _types(vehicle, old.param_set_encode(1, 1, b"X", 1, 9).pack(old)) == ["BAD_DATA"]


def test_a_forged_future_timestamp_does_not_lock_the_stream():
    key = os.urandom(32)
    vehicle = new_mavlink(1, 1, key)
    gcs = new_mavlink(255, 190, key)
    forger = new_mavlink(255, 190, os.urandom(32))
    forger.signing.timestamp = 2**47
    assert _types(vehicle, forger.param_set_encode(1, 1, b"X", 1, 9).pack(forger)) == ["BAD_DATA"]
    assert _types(vehicle, gcs.param_set_encode(1, 1, b"X", 1, 9).pack(gcs)) == ["PARAM_SET"]


def test_parse_datagram_does_not_carry_a_truncated_frame_over():
    mav = new_mavlink(1, 1)
    gcs = new_mavlink(255, 190)
    frame = gcs.param_set_encode(1, 1, b"FORM_DY", 5.0, 9).pack(gcs)
    assert _types(mav, frame[:9]) == ["BAD_DATA"]
    assert _types(mav, frame) == ["PARAM_SET"]  # whole, although the last datagram was cut
    assert _types(mav, frame + frame[:5]) == ["PARAM_SET", "BAD_DATA"]


def test_signing_key_file_forms(tmp_path):
    key = os.urandom(32)
    raw, hexed, short = tmp_path / "raw", tmp_path / "hex", tmp_path / "short"
    raw.write_bytes(key)
    hexed.write_text(key.hex() + "\n")
    short.write_text("secret")
    assert load_signing_key(raw) == key == load_signing_key(hexed)
    with pytest.raises(ValueError, match="32-byte secret"):
        load_signing_key(short)


def test_gamma_row_round_trip_and_rejects():
    row = {2: 4.0, 7: 0.5}
    assert decode_gamma_row(encode_gamma_row(row)) == row
    assert decode_gamma_row(encode_gamma_row({})) == {}
    for bad in (b"", b"\x02" + bytes(9), b"\x01\x00" + bytes(8),
                encode_gamma_row({2: 1.0})[:-1]):
        with pytest.raises(ValueError):
            decode_gamma_row(bad)
    with pytest.raises(ValueError):
        encode_gamma_row({2: math.nan})


@pytest.mark.parametrize(("rows", "fleet", "words", "transient"), [
    ({1: {2: 4.0}, 2: {1: 3.0}}, [1, 2], "FORM_G_2 = 4 here but vehicle 2 has FORM_G_1 = 3",
     False),
    ({1: {2: 4.0}, 2: {1: 4.0}, 3: {}}, [1, 2, 3], "components {1, 2} and {3}", False),
    ({1: {2: 4.0}, 2: {1: 4.0, 3: 4.0}, 3: {2: 2.0}}, [1, 2, 3], "not symmetric", False),
    ({1: {2: 4.0}}, [1, 2], "from vehicle(s) 2", True),
    ({1: {5: 4.0}, 2: {}}, [1, 2], "FORM_G_5: vehicle 5 is not in the fleet", False),
    ({1: {2: 4.0}}, None, "from vehicle(s) 2", True),
])
def test_check_linkage_names_the_failed_condition(rows, fleet, words, transient):
    problem = check_linkage(1, rows, fleet)
    assert problem is not None and words in problem[0] and problem[1] is transient, problem


def test_check_linkage_passes_a_connected_symmetric_matrix():
    rows = {1: {2: 4.0}, 2: {1: 4.0, 3: 4.0}, 3: {2: 4.0}, 9: {1: 1.0}}
    assert check_linkage(1, rows, [1, 2, 3]) is None  # 9 is not in the fleet: ignored
    assert check_linkage(1, {1: {}}, [1]) is None


def test_medium_drops_future_and_implausible_samples_and_counts_them():
    cfg = parse_comms({"period": 0.5})
    relay = Relay(Medium(cfg, [1, 2], 0.0))
    bus = MemoryNetwork().bus(1)
    modem = Modem(cfg, 1, [1, 2], [2], bus)
    pos = {1: ORIGIN, 2: ORIGIN}
    for data in (encode(10, 10_000, 1.0),  # genuine, t = 10 s
                 encode(11, 500_000, 9e3),  # from the future
                 encode(10**6, 10_100, 9e3),  # seq far ahead of its time
                 encode(12, 9_000, 9e3),  # newer seq, older time
                 encode(3, 10_200, 9e3),  # lower seq: passed on (estimator's)
                 encode(12, 11_000, 2.0)):  # genuine, 2 broadcasts later
        relay.take(2, data, 11.0, pos)
    bus.inbox.extend(relay.step(11.0, pos).values())
    bus.inbox.extend(relay.step(11.5, pos).values())
    modem.ingest()
    got = modem.take(11.5)
    assert [(s.seq, s.xi) for s in got] == [(10, 1.0), (3, 9e3), (12, 2.0)]
    link = modem.stats(11.5).links[2]
    assert (link["future"], link["implausible"]) == (1, 2)
    assert modem.rejected == 3 and relay.medium.in_flight == 0
