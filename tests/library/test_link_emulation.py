"""The link layer on its own: the drawn fates follow the settings, the scheduler pipelines, the queue is bounded."""

import threading
import time
import tracemalloc
from functools import partial

import numpy as np
import pytest

from tendril.link import LINK_PROFILES, Link, LinkSettings, Scheduler, seeded_rng


@pytest.fixture()
def scheduler():
    s = Scheduler()
    yield s
    s.close()


def draw(settings: LinkSettings, n: int, seed: int = 3) -> list[list[float]]:
    link = Link(settings, scheduler=None, rng=seeded_rng(seed, "test"))  # delays() never schedules
    return [link.delays() for _ in range(n)]


def test_delay_and_jitter_statistics():
    fates = draw(LinkSettings(delay_ms=50.0, jitter_ms=5.0), 20_000)
    delays = np.array([d for fate in fates for d in fate]) * 1000
    assert len(delays) == 20_000  # no loss, no duplicates
    assert delays.mean() == pytest.approx(50.0, abs=0.2)
    assert delays.std() == pytest.approx(5.0, abs=0.2)


def test_loss_duplication_and_reordering_rates():
    fates = draw(LinkSettings(delay_ms=10.0, loss=0.1, duplicate=0.2, reorder=0.3), 20_000)
    lost = sum(not f for f in fates) / len(fates)
    doubled = sum(len(f) == 2 for f in fates) / sum(bool(f) for f in fates)
    held = np.array([d for f in fates for d in f]) > 0.015  # held back by one more delay: 20 ms
    assert lost == pytest.approx(0.1, abs=0.01)
    assert doubled == pytest.approx(0.2, abs=0.015)
    assert held.mean() == pytest.approx(0.3, abs=0.015)


def test_same_seed_same_fates_and_delays_never_negative():
    settings = LinkSettings(delay_ms=1.0, jitter_ms=5.0, loss=0.3)
    assert draw(settings, 500, seed=9) == draw(settings, 500, seed=9)
    assert draw(settings, 500, seed=9) != draw(settings, 500, seed=10)
    assert min(d for f in draw(settings, 2000) for d in f) >= 0.0


def test_a_perfect_link_calls_straight_through():
    link = Link(LINK_PROFILES["none"], scheduler=None, rng=seeded_rng(None))
    seen = []
    link.send(lambda: seen.append(threading.current_thread()))
    assert seen == [threading.current_thread()]


def test_many_messages_in_flight_at_once(scheduler):
    """500 messages of 100 ms each arrive after about 100 ms in all, not 500 x 100 ms."""
    link = Link(LinkSettings(delay_ms=100.0), scheduler, seeded_rng(1))
    arrived = []
    done = threading.Event()

    def deliver(i):
        arrived.append((i, time.monotonic()))
        if len(arrived) == 500:
            done.set()

    start = time.monotonic()
    for i in range(500):
        link.send(lambda i=i: deliver(i))
    assert done.wait(2.0)
    times = np.array([t for _, t in arrived]) - start
    assert times.min() >= 0.1
    assert times.max() < 0.25
    assert [i for i, _ in arrived] == list(range(500))  # equal delays keep the sending order


def test_jitter_reorders_and_settings_change_in_flight(scheduler):
    link = Link(LinkSettings(delay_ms=200.0), scheduler, seeded_rng(1))
    arrived = []
    link.send(lambda: arrived.append("slow"))
    link.update(LinkSettings(delay_ms=10.0))
    link.send(lambda: arrived.append("fast"))
    time.sleep(0.3)
    assert arrived == ["fast", "slow"]


def test_a_failing_delivery_does_not_stop_the_scheduler(scheduler):
    link = Link(LinkSettings(delay_ms=1.0), scheduler, seeded_rng(1))
    arrived = threading.Event()
    link.send(lambda: 1 / 0)
    link.send(arrived.set)
    assert arrived.wait(1.0)


def test_closing_drops_what_is_in_flight():
    scheduler = Scheduler()
    link = Link(LinkSettings(delay_ms=50.0), scheduler, seeded_rng(1))
    arrived = []
    link.send(lambda: arrived.append(1))
    assert scheduler.pending == 1
    scheduler.close()
    link.send(lambda: arrived.append(2))  # after close: lost, no error
    time.sleep(0.1)
    assert arrived == []


def wait_for(predicate, timeout_s=2.0):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


def test_a_full_link_drops_beyond_its_bound_counts_it_and_keeps_serving(scheduler):
    link = Link(LinkSettings(delay_ms=200.0), scheduler, seeded_rng(1), max_queued=5)
    arrived = []
    for i in range(20):
        link.send(lambda i=i: arrived.append(i), size=10)
    assert link.stats().model_dump() == {"queued": 5, "queued_bytes": 50, "lost": 0, "dropped_full": 15}
    assert wait_for(lambda: len(arrived) == 5)
    assert arrived == [0, 1, 2, 3, 4]  # the first five got in; the rest found the queue full
    assert (link.stats().queued, link.stats().queued_bytes) == (0, 0)  # delivered copies give their room back
    for i in range(20, 23):
        link.send(lambda i=i: arrived.append(i), size=10)
    assert wait_for(lambda: len(arrived) == 8)
    assert arrived[5:] == [20, 21, 22] and link.stats().dropped_full == 15


def test_the_byte_bound_holds_whatever_the_message_count(scheduler):
    link = Link(LinkSettings(delay_ms=200.0), scheduler, seeded_rng(1), max_queued_bytes=1000)
    for size in (300, 300, 300, 300, 2000, 100):  # the 4th and the 2000 do not fit; 100 fills it exactly
        link.send(lambda: None, size=size)
    assert link.stats().model_dump(include={"queued", "queued_bytes", "dropped_full"}) == {
        "queued": 4, "queued_bytes": 1000, "dropped_full": 2}


def test_lost_and_dropped_for_lack_of_room_are_counted_apart(scheduler):
    link = Link(LinkSettings(delay_ms=5000.0, loss=0.3), scheduler, seeded_rng(2), max_queued=100)
    for _ in range(1000):
        link.send(lambda: None, size=1)
    stats = link.stats()
    assert stats.queued == 100
    assert 250 < stats.lost < 350  # about 30 % lost by the emulation, whether or not there was room
    assert stats.lost + stats.queued + stats.dropped_full == 1000


def test_the_memory_a_flooded_link_holds_stays_bounded(scheduler):
    """50 000 payloads of 1 KB sent into a 10 s delay: the link keeps 1000 of them, about 1 MB, not 50 MB."""
    link = Link(LinkSettings(delay_ms=10_000.0), scheduler, seeded_rng(1), max_queued=1000)
    sink = []
    tracemalloc.start()
    try:
        for _ in range(50_000):
            link.send(partial(sink.append, bytes(1024)), size=1024)
        held, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert link.stats().queued_bytes == 1000 * 1024
    assert held < 3 * 1024 * 1024


def test_a_link_must_have_room(scheduler):
    with pytest.raises(ValueError, match="at least one message and one byte"):
        Link(LinkSettings(), scheduler, seeded_rng(1), max_queued=0)
