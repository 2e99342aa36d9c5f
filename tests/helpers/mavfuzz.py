"""MAVLink fuzz corpora for the GCS port and the plant port (deterministic from a seed).

Categories (each a list of datagrams): random bytes (some starting with a MAVLink magic),
truncated frames, frames with a corrupted byte (bad CRC), unknown message ids, MAVLink 1 frames,
valid messages with absurd fields (NaN, inf, +-1e38, out-of-domain ids and counts), valid
messages for other systems or components, and datagrams holding several of these. Nothing in
the corpus is a well-formed request a vehicle should obey (no in-range PARAM_SET, no disarm for
this vehicle...): the vehicle must not act on any of it.
"""

from __future__ import annotations

import math
import random
import socket
import time
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
ABSURD = (math.nan, math.inf, -math.inf, 1e38, -1e38)
PARAM_NAMES = ("FORM_DX", "FORM_DY", "FORM_DZ", "FORM_UD", "FORM_A", "FORM_G_1", "FORM_G_2",
               "CTL_KU", "CTL_KTHETA", "CTL_KQ", "CTL_KPSI", "CTL_KR", "LOS_DELTA",
               "VEH_UMIN", "VEH_UMAX")


def _codec(sysid: int, compid: int) -> M.MAVLink:
    return M.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def _pack(rng: random.Random, msg: M.MAVLink_message, v1: bool = False) -> bytes:
    mav = _codec(rng.choice((255, 254, 1, 7, 200, 0)), rng.choice((190, 1, 0, 250)))
    mav.seq = rng.randrange(256)
    return msg.pack(mav, force_mavlink1=v1)


def _random_bytes(rng: random.Random, n: int) -> list[bytes]:
    out = []
    for _ in range(n):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280)))
        if rng.random() < 0.5:
            data = bytes((rng.choice((0xFD, 0xFE)),)) + data  # looks like a frame start
        out.append(data)
    return out


def _mangled(rng: random.Random, frames: Sequence[bytes], n: int) -> list[bytes]:
    """Truncated frames and frames with one corrupted byte (a bad CRC)."""
    out = []
    for _ in range(n):
        f = rng.choice(frames)
        if rng.random() < 0.5 and len(f) > 2:
            out.append(f[:rng.randrange(1, len(f))])
        else:
            k = rng.randrange(1, len(f))
            out.append(f[:k] + bytes(((f[k] + rng.randrange(1, 256)) & 0xFF,)) + f[k + 1:])
    return out


def _unknown_ids(rng: random.Random, n: int) -> list[bytes]:
    """MAVLink 2 frames of message ids the common dialect does not have (random CRC)."""
    out = []
    for _ in range(n):
        msgid = rng.randrange(60000, 1 << 24)
        payload = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 100)))
        head = bytes((0xFD, len(payload), 0, 0, rng.randrange(256), rng.randrange(256),
                      rng.randrange(256), msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16))
        out.append(head + payload + bytes((rng.randrange(256), rng.randrange(256))))
    return out


def _gcs_absurd(rng: random.Random, sysid: int) -> list[M.MAVLink_message]:
    """Valid messages to vehicle ``sysid`` whose fields no vehicle may act on."""
    mav = _codec(255, 190)
    a = lambda: rng.choice(ABSURD)  # noqa: E731
    msgs: list[M.MAVLink_message] = []
    for name in PARAM_NAMES:
        for value in ABSURD:
            msgs.append(mav.param_set_encode(sysid, 1, name.encode(), value, 9))
    for _ in range(30):
        garbage = bytes(rng.randrange(1, 256) for _ in range(16))
        msgs.append(mav.param_set_encode(sysid, 1, garbage, rng.uniform(-1e3, 1e3), 9))
        msgs.append(mav.param_request_read_encode(sysid, 1, garbage, rng.randrange(-32768, 32768)))
    cmds: list[tuple[int, Callable[[], list[float]]]] = [
        (M.MAV_CMD_COMPONENT_ARM_DISARM, lambda: [rng.choice((*ABSURD, 2.0, -1.0, 0.5))]),
        (M.MAV_CMD_MISSION_START, lambda: [a(), a()]),
        (M.MAV_CMD_DO_SET_MODE, lambda: [a(), rng.choice((*ABSURD, 7.0, 2.5))]),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, lambda: [rng.choice((*ABSURD, -5.0, 1e9)), a()]),
        (M.MAV_CMD_REQUEST_MESSAGE, lambda: [rng.choice((*ABSURD, -3.0, 1e30))]),
        (M.MAV_CMD_DO_REPOSITION, lambda: [a(), a(), a(), a()]),  # unsupported
    ]
    for _ in range(120):
        cmd, prm = rng.choice(cmds)
        p = prm() + [a() for _ in range(7)]
        msgs.append(mav.command_long_encode(sysid, 1, cmd, rng.randrange(256), *p[:7]))
        msgs.append(mav.command_int_encode(sysid, 1, 0, cmd, 0, 0, *p[:4],
                                           rng.randrange(-2**31, 2**31),
                                           rng.randrange(-2**31, 2**31), p[6]))
    for count in (0, 1, 1001, 65535):
        msgs.append(mav.mission_count_encode(sysid, 1, count, 0))
    for mtype in (1, 2, 255):
        msgs.append(mav.mission_count_encode(sysid, 1, 3, mtype))
        msgs.append(mav.mission_clear_all_encode(sysid, 1, mtype))
        msgs.append(mav.mission_request_list_encode(sysid, 1, mtype))
    for _ in range(30):
        seq = rng.randrange(65536)
        msgs.append(mav.mission_item_int_encode(sysid, 1, seq, rng.randrange(256),
                                                rng.randrange(65536), 0, 1, a(), a(), a(), a(),
                                                rng.randrange(-2**31, 2**31),
                                                rng.randrange(-2**31, 2**31), a(), 0))
        msgs.append(mav.mission_item_encode(sysid, 1, seq, 1, 16, 0, 1, 0, 0, 0, 0, a(), a(),
                                            a(), 0))
        msgs.append(mav.mission_request_int_encode(sysid, 1, rng.randrange(100, 65536), 0))
        msgs.append(mav.mission_ack_encode(sysid, 1, rng.randrange(256), 0))
    for lat, lon in ((95e7, 0), (0, 200e7), (-2**31, 2**31 - 1)):
        msgs.append(mav.set_gps_global_origin_encode(sysid, int(lat), int(lon),
                                                     rng.randrange(-2**31, 2**31)))
    for _ in range(20):
        msgs.append(_codec(rng.randrange(256), rng.randrange(256)).heartbeat_encode(
            rng.randrange(256), rng.randrange(256), rng.randrange(256),
            rng.randrange(2**32), rng.randrange(256)))
    return msgs


def _gcs_other_targets(rng: random.Random, sysid: int) -> list[M.MAVLink_message]:
    """Well-formed requests for another system, or another component of this one."""
    mav = _codec(255, 190)
    msgs = []
    for _ in range(40):
        target = rng.choice([s for s in range(2, 255) if s != sysid])
        comp = 1
        if rng.random() < 0.3:
            target, comp = sysid, rng.randrange(2, 256)
        msgs += [
            mav.command_long_encode(target, comp, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                    0, 0, 0, 0, 0, 0, 0),
            mav.mission_clear_all_encode(target, comp, 0),
            mav.param_set_encode(target, comp, b"FORM_UD", 1.6, 9),
            mav.mission_count_encode(target, comp, 3, 0),
        ]
    return msgs


def gcs_corpus(seed: int, sysid: int = 1) -> list[bytes]:
    """A pool of datagrams for vehicle ``sysid``'s GCS port."""
    rng = random.Random(seed)
    valid = [_pack(rng, m) for m in _gcs_absurd(rng, sysid) + _gcs_other_targets(rng, sysid)]
    v1 = [_pack(rng, m, v1=True) for m in _gcs_absurd(rng, sysid)
          if m.get_msgId() < 256 and m.get_type() != "HEARTBEAT"][:200]
    pool = valid + v1 + _random_bytes(rng, 400) + _mangled(rng, valid, 600) + \
        _unknown_ids(rng, 200)
    pool += [b"".join(rng.sample(pool, rng.randrange(2, 5))) for _ in range(200)]
    return pool


def plant_corpus(seed: int, sysid: int = 1) -> list[bytes]:
    """A pool of datagrams for vehicle ``sysid``'s plant port: actuator commands claiming to
    be vehicle ``sysid`` (from another address) or another vehicle, with absurd values, and
    garbage."""
    rng = random.Random(seed)
    valid = []
    for _ in range(300):
        src = sysid if rng.random() < 0.6 else rng.randrange(256)
        mav = _codec(src, 1)
        controls = [rng.choice((*ABSURD, 1.0, -1.0, 0.0)) for _ in range(16)]
        valid.append(mav.hil_actuator_controls_encode(
            rng.choice((0, rng.randrange(2**63))), controls,
            rng.choice((0, M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_AUTO_ENABLED,
                        rng.randrange(256))), rng.randrange(2**63)).pack(mav))
    for _ in range(50):
        mav = _codec(sysid, 1)
        valid.append(mav.heartbeat_encode(12, 0, rng.randrange(256), 3, 4).pack(mav))
        valid.append(mav.odometry_encode(0, 1, 12, *(rng.choice(ABSURD) for _ in range(3)),
                                         [math.nan] * 4, *(rng.choice(ABSURD) for _ in range(6)),
                                         [0.0] * 21, [0.0] * 21).pack(mav))
    pool = valid + _random_bytes(rng, 400) + _mangled(rng, valid, 600) + _unknown_ids(rng, 200)
    pool += [b"".join(rng.sample(pool, rng.randrange(2, 5))) for _ in range(200)]
    return pool


def blast(targets: Sequence[tuple[Sequence[bytes], tuple[str, int]]], count: int, *,
          seed: int = 1, rate: float = 10000.0, flood_every: int = 20000,
          flood: int = 2000, n_sockets: int = 8) -> dict[str, int]:
    """Send ``count`` datagrams drawn from the pools, round robin over ``targets`` ((pool,
    address) pairs), from ``n_sockets`` source ports, at about ``rate`` a second with a burst of
    ``flood`` back to back every ``flood_every``. Returns what was sent per target port."""
    rng = random.Random(seed)
    socks = []
    for _ in range(n_sockets):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
    sent = {str(addr[1]): 0 for _pool, addr in targets}
    t0 = time.monotonic()
    paced = 0
    try:
        for k in range(count):
            pool, addr = targets[k % len(targets)]
            try:
                socks[k % n_sockets].sendto(rng.choice(pool), addr)
            except (BlockingIOError, ConnectionRefusedError):
                pass  # our own buffer full, or an ICMP error from an earlier datagram
            sent[str(addr[1])] += 1
            in_flood = k % flood_every < flood
            if not in_flood:
                paced += 1
                if paced % 100 == 0:
                    ahead = t0 + paced / rate - time.monotonic()
                    if ahead > 0:
                        time.sleep(ahead)
    finally:
        for s in socks:
            s.close()
    return sent
