"""When runs are placed: at once when posted, then again whenever something may have freed their way.

One thread per gateway places the queued runs, oldest first, and fails over the runs of learners that
are gone; it wakes when a learner comes or goes, when a run ends or is cancelled (its robots are free),
and every SCHEDULE_EVERY_S anyway, since another gateway's runs free robots too. Placements of one
gateway happen one at a time (``lock``); between gateways the registry's compare-and-sets decide.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from .assignment import NO_LIVE_LEARNER, Assigner, NoAnswer, requeue
from .schemas import RunSpec
from .storage import NotFound, Registry

log = logging.getLogger("tendril.api")
SCHEDULE_EVERY_S = 1.0
MAX_PLACED_PER_PASS = 100  # unassigned queued runs tried per pass, oldest first
PASS_BUDGET_S = 10.0  # a pass stops trying runs after this long: POST /runs waits on the same lock
# A learner's last statuses (interrupted, on a clean stop) travel beside its token's end: its runs are
# moved only once they have had this long to land, so that the move sees how the learner left them.
DEPARTURE_GRACE_S = 1.0


class Scheduler:
    def __init__(self, registry: Registry):
        self.registry = registry
        self.lock = threading.Lock()  # one placement at a time in this gateway
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="run-scheduler", daemon=True)

    def start(self, assigner: Assigner) -> None:
        """Begin placing, through ``assigner`` (built after the liveliness watch that calls learner_changed)."""
        self.assigner, self.fleet = assigner, assigner.fleet
        self._thread.start()

    def wake(self) -> None:
        self._wake.set()

    def learner_changed(self, learner: str, alive: bool) -> None:
        """From the liveliness subscriber's thread: let the scheduler's thread act (a learner that came
        may take queued runs; the runs of one that went move after DEPARTURE_GRACE_S)."""
        self._wake.set()

    def submit(self, run_id: str, request: RunSpec, shared_key: Callable[[str, RunSpec, list[str]], None]) -> None:
        """Place a run just posted; with no learner token in sight, ``shared_key`` hands it out on
        ``tendril/learner/jobs``. Raising fails the run (POST /runs says why)."""
        with self.lock:
            if not self.fleet.alive():
                self.fleet.refresh(0.5)  # the tokens of learners up before this gateway may still be on their way
            if self.fleet.alive():
                try:
                    self.place(run_id, request)
                except NoAnswer as exc:  # requeued already (place): it waits, and the scheduler tries again
                    log.warning("run %s waits: %s", run_id, exc)
                return
            robots = self._lease_or_wait(run_id, request)
            if robots:
                shared_key(run_id, request, robots)
                self.registry.runs.set_queued_reason(run_id, None)

    def place(self, run_id: str, request: RunSpec) -> str | None:
        """(``lock`` held) Start a queued run if it can start, else record why it waits; the learner it was
        assigned to, or None. Whatever fails once the run is assigned puts it back in the queue, if that
        learner still has it (a compare-and-set: another gateway may have moved it), and is raised only
        then: Refused, NoAnswer, RuntimeError when a robot does not take its link profile, or any other."""
        alive = self.fleet.alive()
        live = self.assigner.answering(alive)
        if not live:
            self.registry.runs.set_queued_reason(run_id, NO_LIVE_LEARNER if not alive else
                                                 f"no live learner answers jobs now ({', '.join(sorted(alive))[:200]})")
            return None
        robots = self._lease_or_wait(run_id, request)
        if not robots:
            return None
        learner = self.assigner.least_loaded(live)
        job = self.assigner.job(request, run_id, robots, learner)  # before the assignment: it may raise
        if not self.registry.runs.assign_learner(run_id, learner):
            return None  # another gateway placed it first, or it ended
        try:
            self.registry.runs.set_queued_reason(run_id, None)
            self.assigner.send(job, learner)
        except Exception as exc:
            if isinstance(exc, NoAnswer):
                self.assigner.silent(learner)
            if requeue(self.registry, run_id, learner, f"learner {learner} did not take it: {exc}"):
                raise
            log.warning("run %s: learner %s did not take it (%s), but it has moved on meanwhile", run_id, learner, exc)
        return learner

    def close(self) -> None:
        self._closed.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(15)

    def _lease_or_wait(self, run_id: str, request: RunSpec) -> list[str]:
        """The run's robots, leased and set to its link profile; [] when it must wait (the reason recorded).
        RuntimeError, with the robots released, when one does not take the link profile."""
        robots, reason = self.assigner.lease(run_id, request)
        if reason is not None:
            self.registry.runs.set_queued_reason(run_id, reason)
            return []
        if request.link_profile is not None:
            try:
                self.assigner.set_links(robots, request.link_profile)
            except RuntimeError:
                self.registry.leases.release(run_id)  # the run fails: its robots go back at once
                raise
        return robots

    def _loop(self) -> None:
        while not self._closed.is_set():
            self._wake.wait(SCHEDULE_EVERY_S)
            self._wake.clear()
            if self._closed.is_set():
                return
            try:
                with self.lock:
                    self._fail_over()
                    self._place_queued()
            except Exception as exc:  # the scheduler must outlive a busy database or a lost router
                log.error("could not place runs: %s", exc)

    def _fail_over(self) -> None:
        """Move the runs of learners whose token has gone (for another gateway's runs too). A learner this
        gateway never saw alive, that holds no token and has a stale run (it died while no gateway watched,
        or before this one started), is taken as gone from now on."""
        for learner in sorted(self.registry.runs.active_by_learner()):
            gone_for = self.fleet.gone_for(learner)  # None: alive, or never seen
            if gone_for is None and learner not in self.fleet.alive() and self.registry.runs.has_stale(learner):
                self.fleet.presume_gone(learner)
                gone_for = self.fleet.gone_for(learner)
            if gone_for is not None and gone_for >= DEPARTURE_GRACE_S:
                self.assigner.fail_over(learner)

    def _place_queued(self) -> None:
        deadline = time.monotonic() + PASS_BUDGET_S
        for run in self.registry.runs.queued_unassigned(MAX_PLACED_PER_PASS):
            if time.monotonic() >= deadline:
                log.info("placing runs took over %g s: the rest wait for the next pass", PASS_BUDGET_S)
                return
            try:
                self.place(run.id, run.request)
            except NoAnswer as exc:  # requeued by place: the learner may be on its way out, its token will tell
                log.warning("run %s waits: %s", run.id, exc)
            except (RuntimeError, ValueError, NotFound) as exc:  # refused, a link profile not taken, a bad job
                self._fail(run.id, exc)
            except Exception as exc:  # a busy database, a lost router: requeued by place, tried again next pass
                log.error("run %s could not be placed now: %s", run.id, exc)

    def _fail(self, run_id: str, exc: Exception) -> None:
        """The run cannot start: it fails with why, unless another gateway has taken it meanwhile."""
        log.warning("run %s was not handed to a learner: %s", run_id, exc)
        try:
            if self.registry.runs.requeue(run_id, None, str(exc)):  # still unassigned (place requeued it)
                self.registry.runs.finish(run_id, None, f"the run was not handed to a learner: {exc}")
        except Exception as again:  # the next runs are tried all the same
            log.error("run %s: could not record that it failed: %s", run_id, again)
