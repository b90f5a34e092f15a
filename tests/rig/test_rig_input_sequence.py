"""Measured inputs (`--listen`): the sequence-number rule against hostile packet streams.

Issue 17: one packet 2**31 - 1 ahead locked out every later real packet (the input held the
forged value to the end), and a sender restarted from 0 was ignored for as long as it had
run before. The rule (circsim.rig.inputs.SequenceWindow, docs/rig.md) is a window ahead of
the last accepted number, modulo 2**32, with resynchronisation to a new sequence.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from rig_helpers import ECHO_MAP

from circsim.rig.inputs import SEQ_RESYNC, SEQ_WINDOW, InputServer, SequenceWindow
from circsim.rig.nodemap import load_map
from circsim.rig.transports import pack_binary


def _play(packets):
    """Run the rule over (seq, is_real) packets; the indices it accepts."""
    w = SequenceWindow()
    taken = []
    for i, seq in enumerate(packets):
        verdict = w.check(seq)
        if verdict in ("accept", "resync"):
            w.commit(seq, verdict)
            taken.append(i)
    return taken


def test_sequence_rule_in_order_with_losses_and_wrap():
    w = SequenceWindow()
    lost = []
    for seq in [2**32 - 3, 2**32 - 2, 2**32 - 1, 0, 1, 5, 6, 6 + SEQ_WINDOW]:
        assert w.check(seq) == "accept", seq
        lost.append(w.commit(seq, "accept"))
    assert lost == [0, 0, 0, 0, 0, 3, 0, SEQ_WINDOW - 1]  # the wrap is not a loss
    assert w.check(6 + SEQ_WINDOW) == "repeated"
    assert w.check(6 + SEQ_WINDOW - 1) == "stale"  # reordered UDP
    assert w.check(6 + 2 * SEQ_WINDOW + 1) == "jump"


@pytest.mark.parametrize("rogue", [2**31, 2**31 - 1, 2**31 + 1, 2**32 - 1, SEQ_WINDOW + 1])
def test_one_rogue_packet_does_not_lock_out_the_real_ones(rogue):
    # before the fix a packet 2**31 - 1 ahead was accepted and every later real packet was
    # "stale" to the end of the run
    real = list(range(100, 200))
    stream = real[:50] + [(100 + 49 + rogue) % 2**32] + real[50:]
    taken = _play(stream)
    assert taken == [i for i in range(len(stream)) if i != 50]


def test_a_restarted_sender_is_taken_up_after_the_resync_run():
    # before the fix a sender restarted from 0 was ignored for as long as it had run before
    old, new = list(range(5000)), list(range(300))
    taken = _play(old + new)
    assert taken == list(range(5000)) + [5000 + k for k in range(SEQ_RESYNC - 1, 300)]


def test_hostile_streams_never_take_over_a_live_sender():
    rng = np.random.default_rng(17)
    real = np.arange(1000, 3000)
    for trial in range(20):
        noise = rng.integers(0, 2**32, size=len(real))  # random sequence numbers
        mixed, is_real = [], []
        for r, n in zip(real, noise, strict=True):
            mixed += [int(r), int(n)] if trial % 2 else [int(n), int(r)]
            is_real += [True, False] if trial % 2 else [False, True]
        taken = set(_play(mixed))
        real_idx = [i for i, f in enumerate(is_real) if f]
        # every real packet is used, from the first when it comes first, else from the
        # SEQ_RESYNC-th (a random packet that came first was taken as the start)
        skip = 0 if trial % 2 else SEQ_RESYNC - 1
        assert set(real_idx[skip:]) <= taken, trial
        assert not set(real_idx[:skip]) & taken
        # a random one is used only as the very first packet, or when it happens to land
        # in the window just ahead (1024 of 2**32 values: ~5e-4 of the 2000 here)
        assert len(taken - set(real_idx)) <= (0 if trial % 2 else 1) + 1
    # replayed (duplicated, then reordered) packets are never used twice
    dup = [s for s in range(50) for _ in (0, 1)]
    assert _play(dup) == list(range(0, 100, 2))
    # a forged packet just inside the window costs at most SEQ_RESYNC - 1 real packets
    stream = list(range(10)) + [9 + SEQ_WINDOW] + list(range(10, 30))
    taken = _play(stream)
    assert taken[:11] == list(range(11))
    assert taken[11:] == list(range(11 + SEQ_RESYNC - 1, len(stream)))


def test_listen_server_survives_rogue_and_restarted_senders(write_map):
    nm = load_map(write_map(ECHO_MAP))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with InputServer(nm, "127.0.0.1", 0) as srv:

        def send(seq, value):
            seen = srv.packets + srv.bad_packets
            tx.sendto(pack_binary(seq, 0.0, [value]), srv.address)
            end = time.monotonic() + 5
            while srv.packets + srv.bad_packets == seen and time.monotonic() < end:
                time.sleep(0.001)

        for seq in range(20):
            send(seq, 1.0)
        send(19 + 2**31 - 1, 99.0)  # one rogue packet far ahead
        for seq in range(20, 40):
            send(seq, 2.0)
        assert srv.value("Vmeas") == 2.0 and srv.packets == 40
        for seq in range(10):  # the sender restarts from 0
            send(seq, 3.0)
        assert srv.value("Vmeas") == 3.0 and srv.resyncs == 1
        assert srv.packets == 40 + 10 - (SEQ_RESYNC - 1)
        assert srv.bad_packets == 1 + SEQ_RESYNC - 1
    tx.close()


def test_docs_state_the_rule_with_the_codes_numbers():
    from pathlib import Path

    from circsim.rig.inputs import SEQ_RUNS

    doc = (Path(__file__).resolve().parents[2] / "docs" / "rig.md").read_text()
    words = {3: "three", 4: "Four"}
    assert f"`1 ≤ d ≤ {SEQ_WINDOW}` (`SEQ_WINDOW`)" in doc
    assert f"a run of {SEQ_RESYNC} (`SEQ_RESYNC`)" in doc
    assert f"{words[SEQ_RUNS]} runs (`SEQ_RUNS`)" in doc
