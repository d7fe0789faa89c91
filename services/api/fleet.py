"""Which learners are alive, from their Zenoh liveliness tokens (``tendril/learner/<id>``).

A learner declares its token once it serves its job keys and holds it while its session lives; the
router drops it when the session goes, cleanly or not (a SIGKILLed learner's connection closes). The
gateway watches the tokens with a liveliness subscriber that also delivers those already declared
(history), and asks for them once at start so that a run posted at once finds the learners already
up. Access control lets learner L declare only L's token (docs/security.md), so a token is proof.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

from tendril.wire import ALL_LEARNER_TOKENS, learner_of_token

log = logging.getLogger("tendril.api")
MAX_LEARNERS = 4096  # tokens come from the network: the set is bounded, later ones are ignored
FIRST_LOOK_S = 1.0  # how long the first liveliness query waits for the tokens already declared


class LiveLearners:
    """The ids of the learners alive now; ``on_change(learner, alive)`` runs (in Zenoh's thread) as
    they come and go."""

    def __init__(self, session, on_change: Callable[[str, bool], None]):
        self._session, self._on_change = session, on_change
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._ever: dict[str, None] = {}  # learners seen alive once: their runs are ours to fail over
        self._gone_at: dict[str, float] = {}  # of those not alive now, when their token went (monotonic)
        self._subscriber = session.liveliness().declare_subscriber(ALL_LEARNER_TOKENS, self._on_token, history=True)
        self.refresh()

    def refresh(self, timeout_s: float = FIRST_LOOK_S) -> None:
        """Ask the router for every token now (the subscriber may still be catching up)."""
        asked = time.monotonic()  # a token that went after this was asked for is not brought back by the answer
        for reply in self._session.liveliness().get(ALL_LEARNER_TOKENS, timeout=timeout_s):
            if reply.ok is not None:
                self._update(str(reply.ok.key_expr), True, asked)

    def alive(self) -> set[str]:
        with self._lock:
            return set(self._alive)

    def gone_for(self, learner: str) -> float | None:
        """Seconds since the learner's token went, or None if it is alive or this gateway never saw it alive
        (nor ``presume_gone`` it: the scheduler does for a tokenless learner with a stale run)."""
        with self._lock:
            gone = self._gone_at.get(learner)
        return None if gone is None else time.monotonic() - gone

    def presume_gone(self, learner: str) -> None:
        """Count a learner this gateway never saw alive, and that holds no token, as gone from now: one that
        died before this gateway started, or while none watched. Its token, if it comes, undoes it."""
        with self._lock:
            if learner in self._alive or learner in self._gone_at:
                return
            if len(self._ever) >= MAX_LEARNERS and learner not in self._ever:
                return  # bounded as the tokens are
            self._ever[learner] = None
            self._gone_at[learner] = time.monotonic()
        log.info("learner %s holds no token and has a stale run: taken as gone", learner)

    def close(self) -> None:
        self._subscriber.undeclare()

    def _on_token(self, sample) -> None:
        self._update(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def _update(self, key: str, alive: bool, asked: float | None = None) -> None:
        """``asked``: when the query that brought this came; a token that went after that stays gone."""
        learner = learner_of_token(key)
        if learner is None:
            return
        with self._lock:
            if alive == (learner in self._alive):
                return
            if alive and asked is not None and self._gone_at.get(learner, float("-inf")) >= asked:
                return  # its DELETE came after the query began: the answer is older than the news
            if alive:
                if len(self._ever) >= MAX_LEARNERS and learner not in self._ever:
                    log.warning("ignoring learner %s: %d learners are known already", learner, MAX_LEARNERS)
                    return
                self._alive.add(learner)
                self._ever[learner] = None
                self._gone_at.pop(learner, None)
            else:
                self._alive.discard(learner)
                self._gone_at[learner] = time.monotonic()  # only learners of _ever get here: bounded
        log.info("learner %s is %s", learner, "alive" if alive else "gone")
        self._on_change(learner, alive)
