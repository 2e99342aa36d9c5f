"""The MAVLink microservices a ground station uses, as clients over one
:class:`~gcs_tools.link.transport.MavlinkTransport`: mission (upload, download), parameters (set
with read-back, read) and commands (COMMAND_LONG, arm, start).

They follow https://mavlink.io/en/services/ (mission, parameter and command
microservices), with timeouts and retries; every failure is raised as a
:class:`~gcs_tools.link.transport.LinkError` naming the vehicle and the step. The mission items
are :mod:`comms.mission_item`'s, as the autopilot's mission store and the waypoint files use
them.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import common as mavlink

from comms.mission_item import MissionItem, encode_item, item_from_message, waypoint
from gcs_tools.link.transport import (
    AUTOPILOT_COMPID,
    GCS_SYSID,
    LinkError,
    LinkTimeout,
    MavlinkTransport,
    Subscription,
    enum_name,
)

MISSION_TYPE = mavlink.MAV_MISSION_TYPE_MISSION


class MissionError(LinkError):
    """The vehicle refused a mission transfer (``result`` is the MAV_MISSION_RESULT)."""

    def __init__(self, sysid: int, what: str, result: int | None = None) -> None:
        self.result = result
        super().__init__(sysid, what)


class ParamRefused(LinkError):
    """PARAM_VALUE came back with a value other than the one set."""

    def __init__(self, sysid: int, what: str, statustexts: Sequence[str]) -> None:
        self.statustexts = list(statustexts)
        super().__init__(sysid, what)


class CommandError(LinkError):
    """COMMAND_ACK with a result other than MAV_RESULT_ACCEPTED."""

    def __init__(self, sysid: int, what: str, result: int) -> None:
        self.result = result
        super().__init__(sysid, what)


def float32(value: float) -> float:
    """``value`` rounded to IEEE single precision, as PARAM_VALUE carries it."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _for_us(msg: mavlink.MAVLink_message) -> bool:
    """A reply addressed to this GCS (or broadcast) about the mission list."""
    target = getattr(msg, "target_system", 0)
    if target not in (0, GCS_SYSID):
        return False
    return getattr(msg, "mission_type", MISSION_TYPE) == MISSION_TYPE


def _refused(link: MavlinkTransport, ack: mavlink.MAVLink_message, what: str,
             why: str = "") -> MissionError:
    """The error of a MISSION_ACK that refuses: ``what``, the result's name, ``why``."""
    name = enum_name("MAV_MISSION_RESULT", ack.type)
    return MissionError(link.sysid, f"{what}: {name}{why}", ack.type)


class MissionClient:
    """The mission microservice: upload and read back the waypoints."""

    def __init__(self, link: MavlinkTransport) -> None:
        self.link = link

    def upload(self, waypoints_ned: Sequence[Sequence[float]]) -> None:
        """Upload NED waypoints (metres) as MAV_CMD_NAV_WAYPOINT items in MAV_FRAME_LOCAL_NED.

        MISSION_COUNT, then answer each MISSION_REQUEST_INT with MISSION_ITEM_INT (and a
        legacy MISSION_REQUEST with MISSION_ITEM) until MISSION_ACK.  Fails on a result
        other than MAV_MISSION_ACCEPTED, naming it.
        """
        link = self.link
        points = [tuple(float(c) for c in p) for p in waypoints_ned]
        for p in points:
            if len(p) != 3 or not all(math.isfinite(c) for c in p):
                raise ValueError(f"waypoint {p} is not three finite numbers")
        n = len(points)
        last = link.mav.mission_count_encode(link.sysid, AUTOPILOT_COMPID, n, MISSION_TYPE)
        tries = 0
        sent_upto = -1
        t0 = time.time()
        with link.subscribe(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")) as sub:
            link.send(last)
            while True:
                msg = sub.get(link.timeout)
                if msg is None:
                    tries += 1
                    if tries > link.retries:
                        stage = "MISSION_COUNT" if sent_upto < 0 else f"item {sent_upto}"
                        raise LinkTimeout(
                            link.sysid,
                            f"mission upload stalled after {stage} of {n}: no reply "
                            f"in {tries} tries of {link.timeout:g} s",
                        )
                    link.send(last)
                    continue
                if not _for_us(msg):
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                        raise _refused(link, msg, "mission upload refused", link.why(t0))
                    if sent_upto < n - 1:
                        raise MissionError(
                            link.sysid,
                            f"mission upload: MISSION_ACK after only {sent_upto + 1} of {n} items",
                        )
                    return
                seq = msg.seq
                if not 0 <= seq < n:
                    raise MissionError(link.sysid, f"mission upload: item {seq} requested of {n}")
                # MISSION_ITEM_INT (x, y in m * 1e4) or, for a vehicle that asked with the
                # legacy MISSION_REQUEST, MISSION_ITEM (x, y in m).
                legacy = msg.get_type() == "MISSION_REQUEST"
                last = encode_item(link.mav, link.sysid, AUTOPILOT_COMPID,
                                   waypoint(seq, points[seq]), as_int=not legacy)
                sent_upto = max(sent_upto, seq)
                tries = 0
                link.send(last)

    def download(self) -> list[MissionItem]:
        """Read the vehicle's mission back (MISSION_REQUEST_LIST ... MISSION_ACK)."""
        link = self.link
        types = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK")
        with link.subscribe(types) as sub:
            count = self._exchange(
                sub,
                link.mav.mission_request_list_encode(link.sysid, AUTOPILOT_COMPID, MISSION_TYPE),
                lambda m: m.get_type() == "MISSION_COUNT",
                "MISSION_COUNT in reply to MISSION_REQUEST_LIST",
            ).count
            items: list[MissionItem] = []
            for seq in range(count):
                msg = self._exchange(
                    sub,
                    link.mav.mission_request_int_encode(
                        link.sysid, AUTOPILOT_COMPID, seq, MISSION_TYPE
                    ),
                    lambda m, seq=seq: m.get_type() != "MISSION_COUNT" and m.seq == seq,
                    f"mission item {seq} of {count}",
                )
                items.append(item_from_message(msg))
            link.send(
                link.mav.mission_ack_encode(
                    link.sysid, AUTOPILOT_COMPID, mavlink.MAV_MISSION_ACCEPTED, MISSION_TYPE
                )
            )
        return items

    def _exchange(
        self,
        sub: Subscription,
        request: mavlink.MAVLink_message,
        match: Callable[[mavlink.MAVLink_message], bool],
        what: str,
    ) -> mavlink.MAVLink_message:
        """Send ``request`` until a matching mission message arrives (MISSION_ACK errors raise)."""
        link = self.link
        for msg in link.replies(sub, request):
            if not _for_us(msg):
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise _refused(link, msg, f"mission download refused while waiting for {what}")
                continue
            if match(msg):
                return msg
        raise LinkTimeout(
            link.sysid, f"no {what} after {link.retries + 1} tries of {link.timeout:g} s"
        )


class ParamClient:
    """The parameter microservice: set with read-back, and read, REAL32 parameters."""

    def __init__(self, link: MavlinkTransport) -> None:
        self.link = link

    def _exchange(
        self, request: mavlink.MAVLink_message, name: str, what: str
    ) -> tuple[mavlink.MAVLink_message, list[str]]:
        """Send ``request`` until PARAM_VALUE for ``name``; also return STATUSTEXTs seen."""
        link = self.link
        t0 = time.time()
        with link.subscribe(("PARAM_VALUE",)) as sub:
            for msg in link.replies(sub, request):
                if msg.param_id == name:
                    return msg, link.texts_since(t0)
        raise LinkTimeout(
            link.sysid,
            f"{what}: no PARAM_VALUE after {link.retries + 1} tries of {link.timeout:g} s",
        )

    def set(self, name: str, value: float) -> float:
        """PARAM_SET a REAL32 parameter and check the PARAM_VALUE echo; returns the value.

        A refusal (the echo keeps another value) raises :class:`ParamRefused` with any
        STATUSTEXT the vehicle sent to explain it.
        """
        link = self.link
        if not math.isfinite(value):
            raise ValueError(f"{name} = {value}: parameter values must be finite")
        if len(name.encode("ascii")) > 16:
            raise ValueError(f"parameter name {name!r} is longer than 16 characters")
        request = link.mav.param_set_encode(
            link.sysid,
            AUTOPILOT_COMPID,
            name.encode("ascii"),
            float(value),
            mavlink.MAV_PARAM_TYPE_REAL32,
        )
        t0 = time.time()
        reply, _ = self._exchange(request, name, f"set {name} = {value:g}")
        if reply.param_value != float32(value):
            texts, why = link.explain(t0)
            raise ParamRefused(
                link.sysid,
                f"set {name} = {value:g} refused: still {reply.param_value:g}{why}",
                texts,
            )
        return reply.param_value

    def get(self, name: str) -> float:
        """PARAM_REQUEST_READ by name; the PARAM_VALUE's value."""
        link = self.link
        request = link.mav.param_request_read_encode(
            link.sysid, AUTOPILOT_COMPID, name.encode("ascii"), -1
        )
        reply, _ = self._exchange(request, name, f"read {name}")
        return reply.param_value


class CommandClient:
    """The command microservice: COMMAND_LONG and its COMMAND_ACK."""

    def __init__(self, link: MavlinkTransport) -> None:
        self.link = link

    def long(self, command: int, *params: float, what: str | None = None) -> None:
        """COMMAND_LONG -> COMMAND_ACK (resent with confirmation+1 on timeout)."""
        link = self.link
        what = what or enum_name("MAV_CMD", command)
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        t0 = time.time()
        with link.subscribe(("COMMAND_ACK",)) as sub:
            for confirmation in range(link.retries + 1):
                link.send(
                    link.mav.command_long_encode(
                        link.sysid, AUTOPILOT_COMPID, command, confirmation, *p
                    )
                )
                deadline = time.monotonic() + link.timeout
                while (msg := sub.get(deadline - time.monotonic())) is not None:
                    if msg.command != command:
                        continue
                    if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + link.timeout
                        continue
                    if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                        return
                    raise CommandError(
                        link.sysid,
                        f"{what} refused: {enum_name('MAV_RESULT', msg.result)}{link.why(t0)}",
                        msg.result,
                    )
        raise LinkTimeout(
            link.sysid,
            f"{what}: no COMMAND_ACK after {link.retries + 1} tries of {link.timeout:g} s",
        )

    def arm(self) -> None:
        self.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, what="arm")

    def disarm(self) -> None:
        self.long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, what="disarm")

    def start_mission(self) -> None:
        # param1 = param2 = 0: from the first item to the last (PX4 and ArduPilot read 0 so).
        self.long(mavlink.MAV_CMD_MISSION_START, 0.0, 0.0, what="start mission")
