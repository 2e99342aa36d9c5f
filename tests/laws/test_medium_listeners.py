"""The medium's address filters (comms.medium.Relay ``listeners``): a receiver gets only the records
of the vehicles it listens to, every fate is still drawn for it, and its count says so."""

from __future__ import annotations

import pytest

from comms.config import LinkConfig, LossConfig
from comms.medium import Medium, Relay
from comms.payload import decode_records, encode

POS = {1: (0.0, 0.0, 10.0), 2: (20.0, 0.0, 10.0), 3: (40.0, 0.0, 10.0)}


def _run(listeners, config):
    medium = Medium(config, [1, 2, 3], 0.01)
    relay = Relay(medium, listeners)
    got: dict[int, list] = {1: [], 2: [], 3: []}
    seq = dict.fromkeys((1, 2, 3), 0)
    for k in range(1, 60):
        t = k * 0.01
        for sender in (1, 2, 3):
            if k % 10 == sender:  # TDMA-like: one sender a step, each every 0.1 s
                relay.take(sender, encode(seq[sender], round(t * 1000), float(k)), t, POS)
                seq[sender] += 1
        for j, batch in relay.step(t + 0.01, POS).items():
            got[j] += decode_records(batch)
    return relay, got


@pytest.mark.parametrize("config", [LinkConfig(),
                                    LinkConfig(loss=LossConfig(model="bernoulli", p=0.4))])
def test_a_receiver_gets_only_the_records_of_those_it_listens_to(config):
    """Without the acoustic model the ignored links are not drawn at all (Medium.deaf_to):
    the heard links' fates, drawn from their own generators, must not change."""
    relay_all, everything = _run(None, config)
    # A chain 1 - 2 - 3: vehicle 1 does not listen to 3, nor 3 to 1.
    relay, got = _run({1: {2}, 2: {1, 3}, 3: {2}}, config)
    assert {r.sender for r in everything[1]} == {2, 3}
    assert {r.sender for r in got[1]} == {2} and {r.sender for r in got[3]} == {2}
    assert {r.sender for r in got[2]} == {1, 3}
    # What it gets is what it got unfiltered from those senders, record for record.
    def key(r):  # a record's arrival is NaN unless delivered
        return (r.sender, r.cause, r.due_us, r.t_sent, r.data)

    causes = {r.cause for rs in everything.values() for r in rs}
    assert causes == ({"delivered"} if config.loss.model == "none" else {"delivered", "lost"})
    for j in (1, 2, 3):
        heard = {1: {2}, 2: {1, 3}, 3: {2}}[j]
        assert [key(r) for r in got[j]] == [key(r) for r in everything[j] if r.sender in heard]
        assert relay.sent_to[j] == len(got[j])  # the rx_due the plant announces
    assert relay.sent_to[1] < relay_all.sent_to[1]
    assert relay.medium.deaf_to == {1: {1, 3}, 2: {2}, 3: {1, 3}}
