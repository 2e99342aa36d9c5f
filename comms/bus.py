"""Eclipse Zenoh transport of the formation samples (one session per autopilot process).

Keys: a vehicle's modem hands its packet (comms.payload) to the medium under
``formation/<fleet>/<sysid>/along``; the medium (in the simulated world: plant_sim.medium_link,
:class:`MediumBus`) subscribes to ``formation/<fleet>/*/along`` and sends each receiver its
records (deliveries with their reception time, losses with their cause) on
``formation/<fleet>/<sysid>/rx``, which only that vehicle subscribes to. Packets never go from
vehicle to vehicle directly. A vehicle holds the liveliness token
``formation/<fleet>/<sysid>/alive`` and watches its neighbours' tokens, so a neighbour whose
process dies is reported (its TCP link closes: measured 2 ms on loopback; a silent host is
noticed only after the Zenoh lease, 10 s by default).

Linkage rows: each vehicle declares the queryable ``formation/<fleet>/<sysid>/gamma`` answering
its own row of the linkage matrix (comms.payload.encode_gamma_row), the one thing only it knows
(it sees its FORM_G_<i> parameters, not the others'). Before arming, :meth:`query_gamma_rows`
asks ``formation/<fleet>/*/gamma`` and collects every reachable vehicle's row, so each autopilot
can check that the whole matrix is symmetric and its graph connected (Theorem 3.5). A query
rather than a publication: the answer is always the current row, also for a vehicle that starts
late or restarts, without a cache that could be stale.

Preflight plans: each vehicle with a mission shares its speed schedule
(comms.payload.encode_plan; what it means and how it is compared: autopilot.plan_check) on
``formation/<fleet>/<sysid>/plan`` twice over: a queryable answering the current one, which an
arming vehicle asks of the whole fleet (``formation/<fleet>/*/plan``, as the linkage rows), and a
put whenever it changes (a delete when the mission is cleared), which every vehicle's
subscriber to ``formation/<fleet>/*/plan`` keeps until the control loop drains it: so a vehicle
that armed first hears of a later, disagreeing upload while the clock is still held. This is a
handshake, not the coordination sample: reliable, congestion control BLOCK, and it never goes
through the simulated acoustic channel (comms.medium), which carries the one number per step of
(3.51) only.

Trust: a sample is attributed to the sysid in its key; the medium refuses what is bad, from the
future or implausible (comms.medium) and the estimator drops replays (autopilot.neighbours).
Who may speak at all is Zenoh's access control (comms.zenoh_auth: mutual TLS and an ACL on the
fleet's keys), on when a credentials folder is given.

Session (zenoh 1.10): peer mode by default, listening on explicit endpoints (default: an
ephemeral loopback port) and connecting to explicit endpoints (e.g. ``tcp/127.0.0.1:7451``); it is
enough that every peer connects to one common peer. Multicast scouting off (by default it picks a
non-loopback interface), gossip scouting on so that peers reached through one another connect
directly, ``scouting/delay`` 0 (the default 0.5 s wait at open only serves multicast discovery)
and connection retries every 0.1 s up to 1 s, so the start order of the vehicles does not matter.
With a ``router`` endpoint the session is a client of that router instead (vehicles on several
hosts).

Mesh (``mesh=True``, ``--zenoh-mesh``: what gcs_tools/mission.py launches on one host): the
endpoints given already link every pair (each vehicle connects to the lower ids', the medium to
every vehicle), so gossip is off and the links use Zenoh's low-latency transport
(``transport/unicast/lowlatency``, QoS off): a put is written to the socket by the calling
thread, instead of being queued for a transmit thread that must first be woken on a CPU the
control loops need. Each of the medium's two hops per packet is on the lockstep's critical
path (bench/README.md, "the medium's hops" and "the low-latency mesh"). Not with gossip: 30
gossiping low-latency peers deadlocked (a receive thread answering gossip held the routing lock
while it blocked writing to a peer whose receive thread did the same, zenoh 1.10.2), and two
that connected to each other at once, directly and through gossip, could lose their link. Both
ends negotiate the transport, so a mesh peer linked to one without it (a router, a peer started
by hand) uses the default transport on that link.

Threading: the medium's record batches (a vehicle's ``rx``) and the vehicles' packets (the
medium's ``along/*``) wait in a ring channel of each subscriber (``maxlen`` newest kept; Zenoh's
receive thread only pushes into it, without Python or the GIL) until the control loop takes
them (:class:`ChannelInbox`); a step that is owed something polls the channel in
:meth:`~FormationBus.wait`, yielding the CPU, for the process's busy-wait budget and then at
growing pauses (comms.busy_wait.poll_wait), bounded by its timeout. Neither comes every step (a
packet per vehicle and period, records at the steps they are due), and each wait is for data
the lockstep announced. A Python callback that set an Event instead ran in Zenoh's thread,
which had to take the GIL from the control loop, and the waiting loop then took it back: 60-80 us
from the callback to the loop on the 2-CPU machine, at each of the medium's two hops per packet
(measured: bench/README.md, "the medium's hops").
The liveliness callbacks (rare) append to a deque and never call Zenoh or block, since a
blocking callback stalls delivery. The linkage-row queryable's callback only replies with the
bytes the control loop last stored (one reference, replaced whole), which is what a Zenoh
queryable callback is for.

Pitfalls measured with zenoh 1.10.2: a Python-callback subscriber runs in a non-daemon Python
thread, so a process that exits without closing its session hangs at exit (an atexit hook is too
late: the interpreter joins that thread first). Use FormationBus as a context manager. Zenoh does
not survive os.fork: start other processes with subprocess or the spawn start method.
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from types import TracebackType

import zenoh

from comms.busy_wait import poll_wait
from comms.payload import decode_gamma_row, decode_plan, encode_gamma_row, encode_plan
from comms.zenoh_auth import Auth, tls_endpoints

_FLEET_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
TLS_ANY_PORT = "tls/127.0.0.1:0"
MESH_HELP = ("every pair of the fleet's peers is linked by the endpoints given (each vehicle "
             "connects to the lower ids', the medium to every vehicle: what mission.py "
             "launches): Zenoh's gossip off and its low-latency transport on (comms.bus)")
_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2.0}


@dataclass(frozen=True, slots=True)
class LivelinessEvent:
    """A neighbour's token appeared (alive=True) or vanished (alive=False) at wall time t_wall."""

    sender: int
    alive: bool
    t_wall: float


def along_key(fleet: str, sysid: int) -> str:
    return f"formation/{fleet}/{sysid}/along"


def alive_key(fleet: str, sysid: int) -> str:
    return f"formation/{fleet}/{sysid}/alive"


def gamma_key(fleet: str, sysid: int | str) -> str:
    return f"formation/{fleet}/{sysid}/gamma"


def plan_key(fleet: str, sysid: int | str) -> str:
    return f"formation/{fleet}/{sysid}/plan"


def rx_key(fleet: str, sysid: int | str) -> str:
    """The medium's records to one receiver (comms.payload.encode_records)."""
    return f"formation/{fleet}/{sysid}/rx"


def _sender(key_expr: object) -> int:
    """The sysid chunk of ``formation/<fleet>/<sysid>/...``; ValueError if it is not one."""
    return int(str(key_expr).split("/")[2])


def _reply(query: zenoh.Query, key: str, payload: bytes) -> None:
    try:
        query.reply(key, payload)
    except zenoh.ZError:
        pass  # the querier went away


def session_config(listen: Sequence[str] = (), connect: Sequence[str] = (),
                   router: str | None = None, auth: Auth | None = None,
                   mesh: bool = False) -> zenoh.Config:
    """The Zenoh configuration described in the module docstring (``auth``: this identity's
    credentials and the fleet's ACL, comms.zenoh_auth; ``mesh``: the endpoints given to the
    fleet's peers already link every pair, so gossip is off and the transport low-latency)."""
    config = zenoh.Config()
    if auth is not None:  # mutual TLS and the fleet's ACL: every endpoint is TLS
        auth.apply(config)
        listen = tls_endpoints(listen) if listen or router is not None else [TLS_ANY_PORT]
        connect = tls_endpoints(connect)
        router = tls_endpoints([router])[0] if router is not None else None
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/delay", "0")
    config.insert_json5("connect/retry", json.dumps(_RETRY))
    if router is not None:
        if listen or connect:
            raise ValueError("a router endpoint excludes listen/connect endpoints")
        if mesh:
            raise ValueError("a router endpoint excludes the mesh (a client links only to it)")
        config.insert_json5("mode", json.dumps("client"))
        config.insert_json5("connect/endpoints", json.dumps([router]))
    else:
        config.insert_json5("mode", json.dumps("peer"))
        config.insert_json5("scouting/gossip/enabled", json.dumps(not mesh))
        if mesh:
            config.insert_json5("transport/unicast/lowlatency", "true")
            config.insert_json5("transport/unicast/qos/enabled", "false")
        # Peers that only connect to a common one reach each other through gossip only if they
        # listen too (a peer does not route between two others): default to an ephemeral
        # loopback port.
        config.insert_json5("listen/endpoints", json.dumps(list(listen) or [LOOPBACK_ANY_PORT]))
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return config


def check_fleet(fleet: str) -> None:
    """ValueError unless ``fleet`` can be one Zenoh key chunk."""
    if not _FLEET_RE.match(fleet):
        raise ValueError(f"fleet name {fleet!r} must be letters, digits, '_', '-' or '.'"
                         " (it is one Zenoh key chunk)")


class ChannelInbox:
    """The samples of one subscriber's ring channel, taken by the control loop: Zenoh's
    receive thread only pushes into the channel (no Python, no GIL)."""

    def __init__(self) -> None:
        self.channel: zenoh.Subscriber | None = None
        self._held: list[zenoh.Sample] = []  # taken off the channel by wait(), not yet drained

    def take(self) -> list[zenoh.Sample]:
        out, self._held = self._held, []
        channel = self.channel
        if channel is not None:
            while (sample := channel.try_recv()) is not None:
                out.append(sample)
        return out

    def _ready(self) -> bool:
        if self._held:
            return True
        sample = self.channel.try_recv() if self.channel is not None else None
        if sample is None:
            return False
        self._held.append(sample)
        return True

    def wait(self, timeout: float, spin: float) -> bool:
        return poll_wait(self._ready, timeout, spin)


class MediumBus:
    """The medium's Zenoh side (plant_sim.medium_link): every vehicle's packets in, each
    receiver's records out. Threading as :class:`FormationBus`: the packets wait in a ring
    channel until the plant's loop drains them."""

    def __init__(self, fleet: str, vehicles: Iterable[int], *, listen: Sequence[str] = (),
                 connect: Sequence[str] = (), router: str | None = None, maxlen: int = 65536,
                 auth: Auth | None = None, mesh: bool = False) -> None:
        check_fleet(fleet)
        self.fleet = fleet
        self.vehicles = tuple(sorted(set(vehicles)))
        self._config = session_config(listen, connect, router, auth, mesh)
        self._maxlen = maxlen
        self._session: zenoh.Session | None = None
        self._sub: zenoh.Subscriber | None = None
        self._pubs: dict[int, zenoh.Publisher] = {}
        self._inbox = ChannelInbox()
        self.spin = 0.0  # wall s :meth:`wait` polls before it blocks (the plant's budget)
        self.bad_keys = 0

    def open(self) -> MediumBus:
        if self._session is not None:
            return self
        self._session = zenoh.open(self._config)
        try:
            self._sub = self._session.declare_subscriber(
                along_key(self.fleet, "*"), zenoh.handlers.RingChannel(self._maxlen))
            self._inbox.channel = self._sub
            for j in self.vehicles:
                self._pubs[j] = self._session.declare_publisher(
                    rx_key(self.fleet, j), reliability=zenoh.Reliability.RELIABLE,
                    congestion_control=zenoh.CongestionControl.BLOCK)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        session, self._session = self._session, None
        self._sub = None
        self._inbox.channel = None  # a closed subscriber is not polled
        self._pubs.clear()
        if session is not None:
            session.close()

    def __enter__(self) -> MediumBus:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def drain(self) -> list[tuple[int, bytes]]:
        """Every (sender, packet) handed over since the last call, each sender's in order."""
        out = []
        for sample in self._inbox.take():
            try:
                out.append((_sender(sample.key_expr), sample.payload.to_bytes()))
            except (ValueError, IndexError):
                self.bad_keys += 1
        return out

    def wait(self, timeout: float) -> bool:
        """Until a packet arrived since the last drain, at most ``timeout`` wall s (polled,
        yielding, for the first ``spin`` s, then at growing pauses: comms.busy_wait)."""
        return self._inbox.wait(timeout, self.spin)

    def send(self, receiver: int, batch: bytes) -> None:
        """One step's records to ``receiver``."""
        pub = self._pubs.get(receiver)
        if pub is not None:
            pub.put(batch)


class FormationBus:
    """Publish own samples, collect the neighbours' samples and liveliness (one vehicle)."""

    def __init__(self, fleet: str, sysid: int, neighbours: Iterable[int], *,
                 listen: Sequence[str] = (), connect: Sequence[str] = (),
                 router: str | None = None, maxlen: int = 4096,
                 auth: Auth | None = None, mesh: bool = False) -> None:
        check_fleet(fleet)
        self.fleet = fleet
        self.sysid = sysid
        self.neighbours = tuple(sorted(set(neighbours) - {sysid}))
        self._config = session_config(listen, connect, router, auth, mesh)
        self._maxlen = maxlen  # samples kept per neighbour between two drain() calls
        self._events: deque[LivelinessEvent] = deque(maxlen=maxlen)
        self._alive: set[int] = set()
        self._alive_lock = threading.Lock()
        self._session: zenoh.Session | None = None
        self._publisher: zenoh.Publisher | None = None
        self._keep: list[object] = []  # the liveliness token: alive as long as the session
        self._subs: dict[int, object] = {}  # neighbour -> its liveliness subscriber
        self._rx: zenoh.Subscriber | None = None  # the medium's records to this vehicle
        self._records = ChannelInbox()
        self.spin = 0.0  # wall s :meth:`wait` polls before it blocks (the autopilot's budget)
        self._gamma_payload = encode_gamma_row({})  # replaced whole, read by the Zenoh thread
        self.bad_rows = 0  # linkage-row replies that did not decode
        self._plan_payload: bytes | None = None  # this vehicle's plan (None: no mission)
        self._plan_publisher: zenoh.Publisher | None = None
        self._plan_sub: zenoh.Subscriber | None = None
        self.bad_plans = 0  # plan samples and replies that did not decode

    # -- lifecycle -------------------------------------------------------------------------
    def open(self) -> FormationBus:
        if self._session is not None:
            return self
        session = zenoh.open(self._config)
        self._session = session
        try:
            self._publisher = session.declare_publisher(
                along_key(self.fleet, self.sysid), reliability=zenoh.Reliability.RELIABLE,
                congestion_control=zenoh.CongestionControl.BLOCK)
            self._rx = session.declare_subscriber(rx_key(self.fleet, self.sysid),
                                                  zenoh.handlers.RingChannel(self._maxlen))
            self._records.channel = self._rx
            self._keep.append(
                session.liveliness().declare_token(alive_key(self.fleet, self.sysid)))
            self._keep.append(session.declare_queryable(gamma_key(self.fleet, self.sysid),
                                                        self._on_gamma_query))
            self._plan_publisher = session.declare_publisher(
                plan_key(self.fleet, self.sysid), reliability=zenoh.Reliability.RELIABLE,
                congestion_control=zenoh.CongestionControl.BLOCK)
            self._keep.append(session.declare_queryable(plan_key(self.fleet, self.sysid),
                                                        self._on_plan_query))
            self._plan_sub = session.declare_subscriber(
                plan_key(self.fleet, "*"), zenoh.handlers.RingChannel(self._maxlen))
            for i in self.neighbours:
                self._subscribe(i)
        except BaseException:
            self.close()
            raise
        return self

    def _subscribe(self, i: int) -> None:
        assert self._session is not None
        self._subs[i] = self._session.liveliness().declare_subscriber(
            alive_key(self.fleet, i), self._liveliness_callback(i), history=True)

    def set_neighbours(self, neighbours: Iterable[int]) -> None:
        """Subscribe to exactly these neighbours (e.g. after a FORM_G_<i> change).

        Called from the control loop, never from a Zenoh callback.
        """
        wanted = set(neighbours) - {self.sysid}
        if self._session is not None:
            for i in set(self._subs) - wanted:
                self._subs.pop(i).undeclare()  # type: ignore[attr-defined]
                with self._alive_lock:
                    self._alive.discard(i)
            for i in sorted(wanted - set(self._subs)):
                self._subscribe(i)
        self.neighbours = tuple(sorted(wanted))

    def close(self) -> None:
        """Close the session (idempotent); its subscribers and token go with it."""
        session, self._session = self._session, None
        self._publisher = self._plan_publisher = self._plan_sub = self._rx = None
        self._records.channel = None  # a closed subscriber is not polled
        self._keep.clear()
        self._subs.clear()
        if session is not None:
            session.close()

    @property
    def closed(self) -> bool:
        return self._session is None

    def __enter__(self) -> FormationBus:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- callbacks (Zenoh thread: append only) ---------------------------------------------
    def _liveliness_callback(self, sender: int):
        events = self._events

        def on_liveliness(sample: zenoh.Sample) -> None:
            alive = sample.kind == zenoh.SampleKind.PUT
            with self._alive_lock:  # held for a set operation only
                if alive:
                    self._alive.add(sender)
                else:
                    self._alive.discard(sender)
            events.append(LivelinessEvent(sender, alive, time.monotonic()))

        return on_liveliness

    def _on_gamma_query(self, query: zenoh.Query) -> None:
        _reply(query, gamma_key(self.fleet, self.sysid), self._gamma_payload)

    def _on_plan_query(self, query: zenoh.Query) -> None:
        payload = self._plan_payload
        if payload is not None:  # no mission: nothing to compare
            _reply(query, plan_key(self.fleet, self.sysid), payload)

    # -- control-loop side -----------------------------------------------------------------
    def publish_gamma(self, row: dict[int, float]) -> None:
        """Answer linkage-row queries with ``row`` ({neighbour: gamma_ji}) from now on."""
        self._gamma_payload = encode_gamma_row(row)

    def query_gamma_rows(self, timeout: float) -> dict[int, dict[int, float]]:
        """Every reachable vehicle's linkage row (this one's too), by sysid.

        Blocks until every matching queryable answered (a few ms on loopback) or ``timeout``
        wall seconds: called when arming, not per control step.
        """
        rows, bad = self._query_all(gamma_key(self.fleet, "*"), decode_gamma_row, timeout)
        self.bad_rows += bad
        return rows

    def publish_plan(self, speeds: tuple[float, ...] | None) -> None:
        """Share this vehicle's plan (comms.payload.encode_plan; None: it has no mission): the
        queryable answers it from now on, and the subscribers get it at once."""
        if self._plan_publisher is None:
            raise RuntimeError("FormationBus is not open")
        self._plan_payload = None if speeds is None else encode_plan(speeds)
        if self._plan_payload is None:
            self._plan_publisher.delete()
        else:
            self._plan_publisher.put(self._plan_payload)

    def query_plans(self, timeout: float) -> dict[int, tuple[float, ...]]:
        """Every reachable vehicle's current plan (this one's too), by sysid; blocks as
        :meth:`query_gamma_rows` does (called when arming and starting)."""
        plans, bad = self._query_all(plan_key(self.fleet, "*"), decode_plan, timeout)
        self.bad_plans += bad
        return plans

    def drain_plans(self) -> list[tuple[int, tuple[float, ...] | None]]:
        """Every (sender, plan) put since the last call, None for a cleared one (this
        vehicle's own included), in arrival order; undecodable ones are counted and dropped."""
        out: list[tuple[int, tuple[float, ...] | None]] = []
        if self._plan_sub is None:
            return out
        while (sample := self._plan_sub.try_recv()) is not None:
            try:
                sender = _sender(sample.key_expr)
                out.append((sender, None if sample.kind == zenoh.SampleKind.DELETE
                            else decode_plan(sample.payload.to_bytes())))
            except (ValueError, IndexError):
                self.bad_plans += 1
        return out

    def _query_all(self, selector: str, decode, timeout: float) -> tuple[dict, int]:
        """({sender: decoded reply} of every queryable matching ``selector``, bad replies)."""
        if self._session is None:
            raise RuntimeError("FormationBus is not open")
        out: dict = {}
        bad = 0
        for reply in self._session.get(selector, timeout=timeout):
            sample = reply.ok
            if sample is None:
                continue
            try:
                out[_sender(sample.key_expr)] = decode(sample.payload.to_bytes())
            except (ValueError, IndexError):
                bad += 1
        return out, bad

    def publish(self, payload: bytes) -> None:
        if self._publisher is None:
            raise RuntimeError("FormationBus is not open")
        self._publisher.put(payload)

    @staticmethod
    def _take(queue: deque) -> list:
        out = []
        while True:
            try:
                out.append(queue.popleft())
            except IndexError:
                return out

    def drain(self) -> list[bytes]:
        """Every record batch the medium sent this vehicle since the last call, in its order
        (Zenoh keeps a publisher's order)."""
        return [sample.payload.to_bytes() for sample in self._records.take()]

    def wait(self, timeout: float) -> bool:
        """Until a batch arrived since the last drain, at most ``timeout`` wall s (polled,
        yielding, for the first ``spin`` s, then at growing pauses: comms.busy_wait)."""
        return self._records.wait(timeout, self.spin)

    def drain_events(self) -> list[LivelinessEvent]:
        """Every liveliness change of the neighbours since the last call."""
        return self._take(self._events)

    def alive_neighbours(self) -> set[int]:
        with self._alive_lock:
            return set(self._alive)
