"""Hostile bytes on a robot's command key, against `tendril sim` running as its own process.

What is checked is what an attacker (or a broken client) on the network meets: a
payload's size is checked before it enters the emulated link, and replies repeat
no run or seq a valid command could not carry. The robot's own bookkeeping under
floods (reply cache, inbox, link bounds) is tested in tests/sim_service and
tests/wire, where its internals can be reached.
"""

import json
import time
from collections import Counter

import pytest
import zenoh
from pydantic import ValidationError

from tendril.link import LinkChange
from tendril.processes import ProcessGroup, free_port, start_router, start_sim
from tendril.robot_client import RobotClient
from tendril.wire import MAX_COMMAND_BYTES, Command, ErrorReply, ReplyMeta, parse_state_message, robot_keys
from tendril.zenoh_config import open_session

ROBOT = "guarded-1"
KEYS = robot_keys(ROBOT)
DELAY_S = 2.0  # long against the time the flood takes to send, so "answered after one delay, not two" shows
MAX_SEQ = 2**63 - 1


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ProcessGroup(tmp_path_factory.mktemp("logs")) as group:
        start_router(group, endpoint)
        start_sim(group, endpoint, [ROBOT])
        s = open_session("client", connect=[endpoint])
        yield s
        s.close()


@pytest.fixture()
def robot(session):
    with RobotClient(session, ROBOT) as client:
        assert until(lambda: all(s.queued == 0 for s in client.info().link_stats.values()))  # nothing left over
        yield client
        client.link(LinkChange(profile="none"))


@pytest.fixture()
def state_messages(session):
    """(arrival time, raw payload) of everything the robot puts on `state`, in arrival order."""
    arrived = []

    def on_sample(sample):
        arrived.append((time.monotonic(), sample.payload.to_bytes()))

    subscriber = session.declare_subscriber(KEYS.state, on_sample)
    yield arrived
    subscriber.undeclare()


def until(predicate, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not (result := predicate()) and time.monotonic() < deadline:
        time.sleep(0.02)
    return result


def put(session, payload: bytes) -> None:
    session.put(KEYS.cmd, payload, congestion_control=zenoh.CongestionControl.BLOCK)


def test_oversized_commands_are_refused_on_arrival_and_take_no_room_in_the_link(session, robot, state_messages):
    robot.link(LinkChange(delay_ms=DELAY_S * 1000))
    sizes = [MAX_COMMAND_BYTES + 1 + 331 * i for i in range(190)] + [1_000_000] * 10  # 17 MB in all
    goto = Command(run="after-the-flood", seq=0, op="goto", state=7).to_json()
    start = time.monotonic()
    for size in sizes:
        put(session, b"{" * size)
    put(session, goto)

    # All 200 refusals are on their way back while the inbound link holds the goto alone.
    stats = until(lambda: (s := robot.info().link_stats)["outbound"].queued == len(sizes) and s)
    assert stats, f"the refusals never queued outbound: {robot.info().link_stats}"
    assert (stats["inbound"].queued, stats["inbound"].queued_bytes) == (1, len(goto))
    assert stats["inbound"].dropped_full == 0

    assert until(lambda: len(state_messages) >= len(sizes))
    refusals = [(t, parse_state_message(raw)) for t, raw in state_messages[: len(sizes)]]
    assert all(isinstance(m, ErrorReply) and (m.run, m.seq, m.code) == (None, None, "invalid") for _, m in refusals)
    assert sorted(m.error for _, m in refusals) == sorted(
        f"command is {size} bytes, more than the limit of {MAX_COMMAND_BYTES}" for size in sizes)
    # one delay (the reply's), not two: the payloads never waited in the inbound link
    assert max(t for t, _ in refusals) - start < 1.6 * DELAY_S

    assert until(lambda: any(b"after-the-flood" in raw for _, raw in state_messages))  # the robot kept serving
    assert robot.info().state == 7


# (command, the run and seq its error reply may echo): nothing a valid command could not carry
BAD_RUNS_AND_SEQS = [
    ({"run": "echo", "seq": 2**70, "op": "step", "action": 1}, "echo", None),
    ({"run": "echo", "seq": -5, "op": "step", "action": 1}, "echo", None),
    ({"run": "echo", "seq": 2.5, "op": "step", "action": 1}, "echo", None),
    ({"run": "r" * 129, "seq": 31, "op": "step", "action": 1}, None, 31),
    ({"run": "", "seq": 32, "op": "step", "action": 1}, None, 32),
    ({"run": "r" * 10_000, "seq": 33, "op": "step", "action": 1}, None, None),  # too large to read at all
    ({"run": "r" * 128, "seq": MAX_SEQ, "op": "fly", "action": 1}, "r" * 128, MAX_SEQ),  # at the bounds: echoed
]


def test_error_replies_echo_run_and_seq_only_when_they_are_valid(session, robot, state_messages):
    for command, _, _ in BAD_RUNS_AND_SEQS:
        put(session, json.dumps(command).encode())
    assert until(lambda: len(state_messages) >= len(BAD_RUNS_AND_SEQS))
    echoed = [json.loads(raw) for _, raw in state_messages]
    # in any order: the oversized one is answered on arrival, ahead of those the robot had to read
    assert Counter((e["run"], e["seq"]) for e in echoed) == Counter((run, seq) for _, run, seq in BAD_RUNS_AND_SEQS)
    assert all(isinstance(parse_state_message(raw), ErrorReply) for _, raw in state_messages)  # the contract holds


@pytest.mark.parametrize("field", ["run", "seq"])
@pytest.mark.parametrize("model", [ReplyMeta, ErrorReply])
def test_replies_carry_run_and_seq_only_in_the_commands_ranges(model, field):
    fields = {"run": "r", "seq": 1, "state": 3, "stamp": 1.0}
    fields |= {"valid": True, "reason": None} if model is ReplyMeta else {"error": "bad"}
    bad = {"run": ["", "r" * 129, 7], "seq": [-1, 2**63, 2**70, 1.5, "1", True]}[field]
    for value in bad:
        with pytest.raises(ValidationError, match=field):
            model(**fields | {field: value})
    good = {"run": "r" * 128, "seq": MAX_SEQ}[field]
    assert getattr(model(**fields | {field: good}), field) == good
