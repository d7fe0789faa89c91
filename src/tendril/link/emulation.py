"""The emulation of a link: each message's fate (delay, jitter, loss, duplication, reordering).

The kernel here has no netem, so the robot service injects the impairments
itself: every message it receives or sends goes through ``Link.send``, which
draws the message's fate from a seeded generator and hands the delivery to a
``Scheduler``. The scheduler keeps a heap of due times on one thread, so any
number of messages (of any number of robots) are in flight at once: a 1.3 s
light time delays each message, it does not serialise them. What a link holds
is bounded in messages and bytes, so a flood cannot exhaust the memory, and it
counts what it loses and what it drops for lack of room (``Link.stats``).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import sys
import threading
import time
import zlib
from collections.abc import Callable
from functools import partial

import numpy as np

from .model import REORDER_MIN_HOLD_MS, LinkSettings, LinkStats

log = logging.getLogger(__name__)

Delivery = Callable[[], object]

# CPython hands the GIL from thread to thread every 5 ms by default: a thread
# woken for a due message (or a Zenoh callback) can wait that long behind a
# busy one, which would swamp a LAN's 1 ms and skew every measured delay.
LATENCY_SWITCH_INTERVAL_S = 0.0005

# What one direction of a link may hold at once. A learner keeps at most a few
# hundred commands in flight (thousands a second over the gateway's 1.3 s would
# still fit); a flood beyond that is dropped rather than held in memory.
DEFAULT_MAX_QUEUED = 10_000
DEFAULT_MAX_QUEUED_BYTES = 64 * 1024 * 1024


def favour_latency() -> float:
    """Hand the GIL over every 0.5 ms in this process; returns the previous interval.

    Call it once in the main function of a process that sends or receives
    over the link (robot service, learner, benchmark).
    """
    previous = sys.getswitchinterval()
    sys.setswitchinterval(LATENCY_SWITCH_INTERVAL_S)
    return previous


class DropCounter:
    """Counts dropped messages from any thread; logs the 1st, 2nd, 4th, 8th... so a flood cannot flood the log."""

    def __init__(self, what: str) -> None:
        self._what = what
        self._count = 0
        self._lock = threading.Lock()

    @property
    def count(self) -> int:
        return self._count

    def add(self) -> None:
        with self._lock:
            self._count += 1
            count = self._count
        if count & (count - 1) == 0:
            log.warning("%s: %d dropped so far", self._what, count)


class Scheduler:
    """Runs callables at their due times (``time.monotonic``) on one daemon thread.

    Deliveries must be quick (a put, a queue append): a slow one holds up the
    others due after it.
    """

    def __init__(self, name: str = "tendril-link") -> None:
        self._heap: list[tuple[float, int, Delivery]] = []
        self._order = itertools.count()  # equal due times keep their order, and callables are never compared
        self._wake = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def call_later(self, delay_s: float, deliver: Delivery) -> None:
        """Run ``deliver`` after ``delay_s`` seconds; dropped silently once closed."""
        due = time.monotonic() + delay_s
        with self._wake:
            if self._closed:
                return
            heapq.heappush(self._heap, (due, next(self._order), deliver))
            if self._heap[0][0] == due:  # a new earliest: the thread must wait less
                self._wake.notify()

    @property
    def pending(self) -> int:
        with self._wake:
            return len(self._heap)

    def close(self) -> None:
        """Stop the thread; deliveries still pending are dropped (the link went down)."""
        with self._wake:
            self._closed = True
            self._heap.clear()
            self._wake.notify()
        self._thread.join()

    def _run(self) -> None:
        while True:
            with self._wake:
                while not self._closed:
                    wait = self._heap[0][0] - time.monotonic() if self._heap else None
                    if wait is not None and wait <= 0:
                        break
                    self._wake.wait(wait)
                if self._closed:
                    return
                _, _, deliver = heapq.heappop(self._heap)
            try:
                deliver()
            except Exception:  # one failed delivery must not take the link down
                log.exception("link delivery failed")


def seeded_rng(seed: int | None, *names: str) -> np.random.Generator:
    """A generator for one named stream (e.g. robot id and direction) of a seeded run.

    The same seed and names give the same draws whatever order the streams are
    made in; no seed gives fresh entropy.
    """
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng([seed, *(zlib.crc32(n.encode()) for n in names)])


class Link:
    """One direction of an emulated link; settings can change while messages are in flight.

    It holds at most ``max_queued`` copies and ``max_queued_bytes`` payload
    bytes waiting for their due time; a copy that does not fit is dropped and
    counted. Both bounds may be changed at any time and apply from the next copy.
    """

    def __init__(
        self,
        settings: LinkSettings,
        scheduler: Scheduler,
        rng: np.random.Generator,
        max_queued: int = DEFAULT_MAX_QUEUED,
        max_queued_bytes: int = DEFAULT_MAX_QUEUED_BYTES,
        name: str = "link",
    ) -> None:
        if max_queued < 1 or max_queued_bytes < 1:
            raise ValueError(f"a link must hold at least one message and one byte, got max_queued={max_queued},"
                             f" max_queued_bytes={max_queued_bytes}")
        self.update(settings)
        self.max_queued = max_queued
        self.max_queued_bytes = max_queued_bytes
        self._scheduler = scheduler
        self._rng = rng
        self._lock = threading.Lock()  # numpy generators are not thread-safe; it guards the counters too
        self._queued = self._queued_bytes = self._lost = 0
        self._dropped_full = DropCounter(f"{name}: queue full")

    @property
    def settings(self) -> LinkSettings:
        return self._settings

    def update(self, settings: LinkSettings) -> None:
        """New settings for messages sent from now on; those in flight keep their fate."""
        self._settings = settings
        self._perfect = settings.is_perfect  # checked per message, so worked out once

    def delays(self) -> list[float]:
        """Draw one message's fate: the delay in seconds of each copy delivered (none if lost)."""
        s = self._settings
        with self._lock:
            if s.loss and self._rng.random() < s.loss:
                self._lost += 1
                return []
            copies = 2 if s.duplicate and self._rng.random() < s.duplicate else 1
            delays = []
            for _ in range(copies):
                ms = s.delay_ms + (s.jitter_ms * self._rng.standard_normal() if s.jitter_ms else 0.0)
                if s.reorder and self._rng.random() < s.reorder:
                    ms += max(s.delay_ms, REORDER_MIN_HOLD_MS)
                delays.append(max(ms, 0.0) / 1000.0)
            return delays

    def stats(self) -> LinkStats:
        """What the link holds now, and what it has lost and dropped since it was made."""
        with self._lock:  # one consistent moment
            queued, queued_bytes, lost = self._queued, self._queued_bytes, self._lost
        return LinkStats(queued=queued, queued_bytes=queued_bytes, lost=lost, dropped_full=self._dropped_full.count)

    def send(self, deliver: Delivery, size: int = 0) -> None:
        """Pass one message of ``size`` payload bytes: call ``deliver`` once per copy, when it arrives.

        A copy due at once is delivered in the caller's thread, so a perfect
        link costs a function call and nothing more (and holds nothing).
        """
        if self._perfect:
            deliver()
            return
        for delay in self.delays():
            if delay <= 0.0:
                deliver()
            elif self._reserve(size):
                self._scheduler.call_later(delay, partial(self._arrive, deliver, size))

    def _reserve(self, size: int) -> bool:
        """Room for one more copy of ``size`` bytes, or False (counted) when the queue is full."""
        with self._lock:
            if self._queued < self.max_queued and self._queued_bytes + size <= self.max_queued_bytes:
                self._queued += 1
                self._queued_bytes += size
                return True
        self._dropped_full.add()
        return False

    def _arrive(self, deliver: Delivery, size: int) -> None:
        with self._lock:  # first: a failing delivery must not keep its room
            self._queued -= 1
            self._queued_bytes -= size
        deliver()
