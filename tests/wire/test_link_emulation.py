"""The link layer on its own: the drawn fates follow the settings, the scheduler pipelines."""

import threading
import time

import numpy as np
import pytest

from tendril.link import Link, Scheduler, seeded_rng
from tendril.wire import LINK_PROFILES, LinkSettings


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
