"""The robot service over a real Zenoh router: at-most-once, bad payloads, info, several robots, the link."""

import json
import random
import threading
import time
import uuid

import numpy as np
import pytest
import zenoh

import tendril
from tendril.errors import InputError
from tendril.link import LINK_PROFILES, LinkChange
from tendril.robot_client import CommandFailed
from tendril.wire import (
    MAX_COMMAND_BYTES,
    Command,
    ErrorReply,
    parse_state_message,
    robot_keys,
)

STRAIGHT = 7  # S8 of the planar lattice
UP, STAY, DOWN, LEFT, STAY_2, RIGHT = range(6)


class Collector:
    """Everything published on one key, with its arrival time (wall clock, as the robot's stamps)."""

    def __init__(self, session, key):
        self.samples: list[tuple[float, bytes, bytes | None]] = []
        self._arrived = threading.Condition()
        self._subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample):
        now = time.time()
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        with self._arrived:
            self.samples.append((now, sample.payload.to_bytes(), attachment))
            self._arrived.notify_all()

    def wait_for(self, count, timeout_s=5.0) -> bool:
        with self._arrived:
            return self._arrived.wait_for(lambda: len(self.samples) >= count, timeout_s)

    def wait_until(self, predicate, timeout_s=5.0) -> bool:
        """Wait until predicate(messages()) holds."""
        with self._arrived:
            return self._arrived.wait_for(lambda: predicate(self.messages()), timeout_s)

    def messages(self):
        """(arrival time, parsed state message) of every sample, camera attachments included."""
        return [(t, parse_state_message(attachment or payload)) for t, payload, attachment in self.samples]

    def close(self):
        self._subscriber.undeclare()


@pytest.fixture()
def collect(learner_session):
    made = []

    def make(robot, channel):
        made.append(Collector(learner_session, getattr(robot_keys(robot), channel)))
        return made[-1]

    yield make
    for c in made:
        c.close()


def put_command(session, robot, **fields):
    session.put(robot_keys(robot).cmd, Command(**fields).to_json())


def test_reset_and_steps_return_the_image_and_the_new_state(client):
    alpha = client("alpha")
    reply = alpha.reset(STRAIGHT)
    assert (reply.meta.state, reply.meta.valid) == (STRAIGHT, True)
    assert reply.image().shape == (64, 64, 3)
    assert abs(reply.meta.stamp - time.time()) < 5.0
    assert alpha.step(UP).meta.state == 2
    limit = alpha.step(UP).meta
    assert (limit.state, limit.valid, limit.reason) == (2, False, "limit")
    with pytest.raises(CommandFailed, match="outside"):
        alpha.submit("goto", state=99).result(timeout=5)


def test_the_same_command_several_times_moves_once_and_gets_identical_replies(client, collect, learner_session):
    client("alpha").reset(STRAIGHT)
    camera, state = collect("alpha", "camera"), collect("alpha", "state")
    run = uuid.uuid4().hex
    put_command(learner_session, "alpha", run=run, seq=0, op="goto", state=STRAIGHT)  # this run places the robot
    for _ in range(5):
        put_command(learner_session, "alpha", run=run, seq=1, op="step", action=RIGHT)  # S8 -> S9 -> S10 if repeated
    # the reset's own state message may still be on its way: keep this run's messages only
    def ours(samples):  # this run's step, not the reset before nor the goto
        return [x for x in samples if (lambda m: (m.run, m.seq) == (run, 1))(parse_state_message(x[2] or x[1]))]

    assert camera.wait_until(lambda _: len(ours(camera.samples)) >= 5)
    assert state.wait_until(lambda _: len(ours(state.samples)) >= 5)
    assert len({(payload, attachment) for _, payload, attachment in ours(camera.samples)}) == 1
    assert len({payload for _, payload, _ in ours(state.samples)}) == 1
    meta = parse_state_message(ours(state.samples)[0][1])
    assert (meta.run, meta.seq, meta.state, meta.valid) == (run, 1, STRAIGHT + 1, True)
    assert client("alpha").info().state == STRAIGHT + 1


def bad_payloads(count: int) -> list[tuple[bytes, str | None, int | None]]:
    """(payload, run, seq) of malformed commands; run and seq where the robot can read them."""
    rng = random.Random(11)
    fixed = [
        (b"", None, None),
        (b"\x00\xff\xfe", None, None),
        (b"null", None, None),
        (b"42", None, None),
        (b'"step"', None, None),
        (b"[]", None, None),
        (b"{}", None, None),
        (b"NaN", None, None),
        (b"[" * 2000 + b"]" * 2000, None, None),
        (b"x" * (MAX_COMMAND_BYTES + 1), None, None),
        (b"{" * 100_000, None, None),
        (b'{"run": "bad", "seq": 1, "op": "step"}', "bad", 1),
        (b'{"run": "bad", "seq": 2, "op": "step", "action": "1"}', "bad", 2),
        (b'{"run": "bad", "seq": 3, "op": "step", "action": 1.0}', "bad", 3),
        (b'{"run": "bad", "seq": 4, "op": "step", "action": -1}', "bad", 4),
        (b'{"run": "bad", "seq": 5, "op": "step", "action": 6}', "bad", 5),
        (b'{"run": "bad", "seq": 6, "op": "goto", "state": 15}', "bad", 6),
        (b'{"run": "bad", "seq": 7, "op": "reset", "state": -3}', "bad", 7),
        (b'{"run": "bad", "seq": 8, "op": "warp", "state": 3}', "bad", 8),
        (b'{"run": "bad", "seq": 9, "op": "step", "action": 1, "state": 2}', "bad", 9),
        (b'{"run": "bad", "seq": 10, "op": "step", "action": 1, "extra": 1}', "bad", 10),
        (b'{"run": "bad", "seq": "11", "op": "step", "action": 1}', "bad", None),
        (b'{"run": 12, "seq": 12, "op": "step", "action": 1}', None, 12),
    ]
    payloads = list(fixed)
    while len(payloads) < count:
        n = rng.randrange(1, 300)
        payloads.append((bytes(rng.randrange(256) for _ in range(n)), None, None))
    return payloads


def test_hundreds_of_bad_payloads_get_errors_and_the_robot_keeps_serving(client, collect, learner_session):
    alpha = client("alpha")
    alpha.reset(STRAIGHT)
    state = collect("alpha", "state")
    payloads = bad_payloads(400)
    for payload, _, _ in payloads:
        learner_session.put(robot_keys("alpha").cmd, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    assert state.wait_for(len(payloads), timeout_s=10)
    errors = [m for _, m in state.messages()]
    assert all(isinstance(m, ErrorReply) and m.state == STRAIGHT for m in errors)
    readable = {(m.run, m.seq) for m in errors} - {(None, None)}
    assert readable == {(run, seq) for _, run, seq in payloads if (run, seq) != (None, None)}
    assert alpha.step(DOWN).meta.state == 12


def test_info_queryable(client, learner_session):
    replies = list(learner_session.get(robot_keys("beta").info, timeout=5.0))
    assert len(replies) == 1
    info = json.loads(replies[0].ok.payload.to_bytes())
    assert info["robot"] == "beta"
    assert info["version"] == tendril.__version__
    assert info["scenario"]["name"] == "planar"
    assert info["lattice"]["n_states"] == 15 and info["lattice"]["actions"][0] == "up"
    assert info["link"]["profile"] == "none"
    assert info["max_command_bytes"] == MAX_COMMAND_BYTES
    beta = client("beta")
    beta.reset(3)
    assert beta.info().state == 3


def test_several_robots_in_one_process_are_independent_and_pipelined(client):
    alpha, beta = client("alpha"), client("beta")
    alpha.reset(3)
    beta.reset(11)
    assert (alpha.step(RIGHT).meta.state, beta.step(LEFT).meta.state) == (4, 10)
    assert (alpha.info().state, beta.info().state) == (4, 10)
    for robot in (alpha, beta):
        robot.link(LinkChange(delay_ms=150.0))
    start = time.monotonic()
    futures = [robot.submit("step", action=STAY) for robot in (alpha, beta) for _ in range(5)]
    replies = [f.result(timeout=5) for f in futures]
    elapsed = time.monotonic() - start
    assert [r.meta.state for r in replies] == [4] * 5 + [10] * 5
    assert 0.3 <= elapsed < 0.5  # one round trip of 2 x 150 ms for all ten, not ten round trips


def test_the_link_changes_at_run_time(client, collect, learner_session):
    alpha = client("alpha")
    learner_session.put(robot_keys("alpha").link, LinkChange(profile="lan").to_json())
    deadline = time.monotonic() + 5
    while alpha.link().profile != "lan" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert alpha.link() == LINK_PROFILES["lan"]
    slow = alpha.link(LinkChange(delay_ms=100.0))
    assert (slow.profile, slow.delay_ms, slow.jitter_ms) == ("lan", 100.0, 0.2)
    start = time.monotonic()
    alpha.reset(STRAIGHT)
    assert time.monotonic() - start >= 0.2
    with pytest.raises(InputError, match="loss"):
        alpha.link(LinkChange(loss=2.0))
    state = collect("alpha", "state")
    learner_session.put(robot_keys("alpha").link, b'{"profile": "mars"}')
    assert state.wait_until(lambda messages: any(isinstance(m, ErrorReply) for _, m in messages))
    error = next(m for _, m in state.messages() if isinstance(m, ErrorReply))
    assert (error.run, error.seq) == (None, None)
    assert "unknown link profile 'mars'" in error.error
    assert alpha.link().delay_ms == 100.0  # refused changes change nothing
    alpha.link(LinkChange(profile="none"))
    start = time.monotonic()
    alpha.step(STAY)
    assert time.monotonic() - start < 0.05


def measure(session, collect, robot, count, spacing_s=0.0025):
    """Send `count` stay steps; per seq answered (sent, applied, first reply arrived) and replies per seq.

    All three are wall-clock times of this machine, so applied - sent is the
    inbound delay and arrived - applied the outbound one.
    """
    state = collect(robot, "state")
    run = uuid.uuid4().hex
    sent = {}
    for seq in range(count):
        sent[seq] = time.time()
        put_command(session, robot, run=run, seq=seq, op="step", action=STAY)
        time.sleep(spacing_s)
    time.sleep(0.4)  # longer than any delay drawn in these tests
    times: dict[int, tuple[float, float, float]] = {}
    replies_per_seq = np.zeros(count, int)
    for arrived, meta in state.messages():
        if meta.run != run:  # a late reply of an earlier test
            continue
        replies_per_seq[meta.seq] += 1
        times.setdefault(meta.seq, (sent[meta.seq], meta.stamp, arrived))
    return times, replies_per_seq


def one_way_ms(times):
    """Inbound and outbound delays in ms, in seq order."""
    rows = np.array([times[seq] for seq in sorted(times)])
    return (rows[:, 1] - rows[:, 0]) * 1000, (rows[:, 2] - rows[:, 1]) * 1000


def test_measured_delay_jitter_and_loss(client, collect, learner_session):
    client("beta").link(LinkChange(profile="none", delay_ms=20.0, jitter_ms=4.0, loss=0.1))
    times, replies = measure(learner_session, collect, "beta", 300)
    inbound, outbound = one_way_ms(times)
    assert len(times) / 300 == pytest.approx(0.9 * 0.9, abs=0.07)  # lost going up or coming down
    assert replies.max() == 1  # no duplicates asked for, none made
    # median and interquartile spread: a loaded machine's occasional late wake-up does not move them
    assert np.median(inbound) == pytest.approx(20.0, abs=2.0)
    assert iqr_sigma(inbound) == pytest.approx(4.0, abs=1.2)
    assert np.median(outbound) == pytest.approx(20.0, abs=2.5)  # plus encoding the PNG and the last hop
    assert iqr_sigma(outbound) == pytest.approx(4.0, abs=1.5)


def iqr_sigma(values):
    """The standard deviation a normal sample with this interquartile range has."""
    q1, q3 = np.percentile(values, [25, 75])
    return (q3 - q1) / 1.349


def test_measured_link_matches_the_gateway_fast_profile(client, collect, learner_session):
    profile = client("beta").link(LinkChange(profile="gateway-fast"))
    d, j, loss, dup, reorder = profile.delay_ms, profile.jitter_ms, profile.loss, profile.duplicate, profile.reorder
    times, replies = measure(learner_session, collect, "beta", 400)
    inbound, _ = one_way_ms(times)
    # a seq is answered if its command got through and at least one reply to one of its copies did
    answered = (1 - loss) * (1 - dup) * (1 - loss) + (1 - loss) * dup * (1 - loss**2)
    assert len(times) / 400 == pytest.approx(answered, abs=0.05)
    assert inbound.mean() == pytest.approx(d + reorder * d, abs=4.0)
    assert inbound.std() == pytest.approx(np.sqrt(j**2 + reorder * (1 - reorder) * d**2), abs=5.0)
    doubled = (replies[replies > 0] > 1).mean()
    assert 0.03 < doubled < 0.2  # duplicated commands are answered twice, duplicated replies arrive twice


def test_reordered_messages_are_held_back_and_overtaken(client, collect, learner_session):
    # a held-back message takes twice the delay; the margin absorbs a loaded machine's lateness
    client("beta").link(LinkChange(profile="none", delay_ms=40.0, reorder=0.25))
    times, _ = measure(learner_session, collect, "beta", 300)
    inbound, _ = one_way_ms(times)
    assert (inbound > 60.0).mean() == pytest.approx(0.25, abs=0.07)  # 80 ms instead of 40
    applied = np.array([times[seq][1] for seq in sorted(times)])
    assert (np.diff(applied) < 0).any()  # a later command was applied before an earlier one


def test_retransmission_over_a_lossy_duplicating_link_never_moves_twice(client):
    beta = client("beta", retransmit_s=0.08, attempts=20)
    beta.reset(STRAIGHT)
    beta.link(LinkChange(profile="none", delay_ms=5.0, jitter_ms=2.0, loss=0.3, duplicate=0.3, reorder=0.1))
    expected = STRAIGHT
    for i in range(20):
        action = RIGHT if i % 2 == 0 else LEFT
        expected += 1 if action == RIGHT else -1
        assert beta.step(action).meta.state == expected


def wait_for_stats(robot, predicate, timeout_s=5.0):
    """The robot's link_stats (from info) once predicate(stats) holds; the last seen otherwise."""
    deadline = time.monotonic() + timeout_s
    while not predicate(stats := robot.info().link_stats) and time.monotonic() < deadline:
        time.sleep(0.02)
    return stats


def test_a_full_inbound_link_drops_counts_and_keeps_serving(client, collect, learner_session, sim_host, monkeypatch):
    alpha = client("alpha")
    monkeypatch.setattr(sim_host.robots["alpha"].inbound, "max_queued", 3)
    alpha.link(LinkChange(profile="none", delay_ms=500.0))
    before = alpha.info().link_stats["inbound"].dropped_full
    state = collect("alpha", "state")
    run = uuid.uuid4().hex
    for seq in range(10):
        put_command(learner_session, "alpha", run=run, seq=seq, op="goto", state=STRAIGHT)
    stats = wait_for_stats(alpha, lambda s: s["inbound"].dropped_full == before + 7)
    assert (stats["inbound"].queued, stats["inbound"].dropped_full - before) == (3, 7)
    assert state.wait_until(lambda messages: len([m for _, m in messages if m.run == run]) == 3)
    time.sleep(0.3)  # nothing else of this run comes: the seven were dropped, not delayed
    assert sorted(m.seq for _, m in state.messages() if m.run == run) == [0, 1, 2]
    alpha.link(LinkChange(profile="none"))
    assert alpha.goto(3).meta.state == 3


def test_commands_beyond_the_robots_inbox_are_dropped_and_counted(client, learner_session, sim_host, monkeypatch):
    """A robot that cannot keep up holds 4 waiting commands here (1024 in service), not all of a flood."""
    service = sim_host.robots["alpha"]
    alpha = client("alpha")
    monkeypatch.setattr(service._inbox, "maxsize", 4)
    entered, release = threading.Event(), threading.Event()
    handle = service.handler.handle

    def slow(raw):
        entered.set()
        release.wait(5.0)
        return handle(raw)

    monkeypatch.setattr(service.handler, "handle", slow)
    before = alpha.info().link_stats["inbound"].dropped_full
    run = uuid.uuid4().hex
    put_command(learner_session, "alpha", run=run, seq=0, op="goto", state=STRAIGHT)
    assert entered.wait(5.0)  # the worker is busy with seq 0 ...
    for seq in range(1, 10):  # ... so 4 of these wait and 5 are dropped
        put_command(learner_session, "alpha", run=run, seq=seq, op="goto", state=STRAIGHT)
    stats = wait_for_stats(alpha, lambda s: s["inbound"].dropped_full == before + 5)
    assert stats["inbound"].dropped_full - before == 5
    release.set()
    monkeypatch.setattr(service.handler, "handle", handle)
    assert alpha.goto(4).meta.state == 4  # the robot serves again once it has caught up
