"""The gateway's RunDispatcher over Zenoh: runs go to one learner each, its reports come back.

Learners are known by their liveliness tokens (fleet.py). A run is placed (assignment.py) on the live
learner with the fewest active runs: its robots are leased first, the assignment is recorded in the
registry, then the job goes as a query on that learner's own ``tendril/learner/<id>/jobs``, naming it as
the assignee; the learner's reply is the acknowledgement. A run whose robots are held, or placed while
no learner is alive, waits ``queued`` with the reason and is placed as soon as it can be. When a
learner's token disappears its runs go, with their leases, to another live learner, which resumes them
from the checkpoint they left with the gateway (PUT /runs/{id}/checkpoint); with none alive they wait.

With no token in sight when a run is posted, the job goes on the shared ``tendril/learner/jobs`` (a
single learner of an earlier version); a run nobody takes there fails at once with a message saying so.

Reports are read on each learner's own key, ``tendril/learner/<learner>/runs/<run>/status``, whose
``<learner>`` must be the status's ``learner`` field, and count only when that is the run's assigned
learner. The router's access control lets only learner L put on L's key, so neither another learner nor
anyone else can finish, fail or cancel a run; such statuses are ignored and logged once per run.
(Without access control, ``--insecure``, the key is only a claim.)

A run that names a ``link_profile`` has it set on its robots before the job goes out, with a link
change query on each ``tendril/<robot>/link``: learners may not change links, only operators and the
gateway (docs/security.md). A robot that does not answer or refuses fails the run, with a message
naming it.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path

from tendril.errors import InputError
from tendril.wire import (
    LEARNER_JOBS_KEY,
    RunStatus,
    parse_run_status,
    learner_status_key,
    run_cancel_key,
)
from tendril.zenoh_config import open_session

from .assignment import Assigner
from .fleet import LiveLearners
from .placing import Scheduler
from .schemas import RunRequest, RunSpec
from .storage import Conflict, NotFound, Registry

log = logging.getLogger("tendril.api")
PROGRESS_EVERY_S = 0.5  # each report is one fsynced write
# Per-run memory of the dispatcher is dropped when a run ends; these bound what
# runs that never end (a learner that died) or forged run ids can leave behind.
MAX_TRACKED_RUNS = 10_000
STALE_AFTER_S = 60.0  # silence after which a running run is marked stale (TENDRIL_API_RUN_STALE_S)
# Statuses can overtake the acknowledgement they follow; until it is handled, the
# latest status of at most this many learners is held per run (the real one is among them).
MAX_HELD_LEARNERS = 8
# A final status the registry could not take is tried again at each stale sweep;
MAX_RETRIED_ENDS = 1000  # and at most this many of them are kept (the learner repeats its own too),
END_TRIES = 60  # each this many times at most: a status the registry can never take is dropped, logged


class ZenohDispatcher:
    def __init__(self, registry: Registry, endpoint: str | None, job_timeout_s: float = 5.0,
                 config_file: Path | None = None, stale_after_s: float = STALE_AFTER_S):
        self.registry, self.job_timeout_s, self.stale_after_s = registry, job_timeout_s, stale_after_s
        self._lock = threading.Lock()  # statuses and acknowledgements are handled one at a time
        self._last_report: dict[str, float] = {}
        self._held: dict[str, dict[str, RunStatus]] = {}  # run -> learner -> its latest status, while submitting
        self._warned: dict[str, None] = {}  # what was logged already, oldest first
        self._heard: dict[str, float] = {}  # run -> when its learner last spoke of it (monotonic), bounded
        self._unsaved_ends: dict[str, tuple[RunStatus, str | None, int]] = {}  # run -> final status refused, tries
        self._started = time.monotonic()  # runs not heard of since this gateway started count from here
        self._closed = threading.Event()
        self.session = open_session("client", connect=[endpoint] if endpoint else [], connect_timeout_s=10.0,
                                    config_file=config_file)
        self.scheduler = Scheduler(registry)
        self.fleet = self._status = None
        try:  # a failure half way leaves no session open and no thread running
            self.fleet = LiveLearners(self.session, self.scheduler.learner_changed)
            self.scheduler.start(Assigner(registry, self.session, self.fleet, job_timeout_s))
            # the learner's own status key: the ACL lets only learner L put on tendril/learner/L/runs/*/status
            self._status = self.session.declare_subscriber(learner_status_key("*", "*"), self._on_status)
            self._sweeper = threading.Thread(target=self._sweep_stale, name="stale-runs", daemon=True)
            self._sweeper.start()
        except BaseException:
            self.close()
            raise

    def _sweep_stale(self) -> None:
        """Mark running runs stale once their learner has said nothing of them for ``stale_after_s``.

        A learner reports every half second while a run is under way, so silence means it is gone
        (killed, or cut off); a report that comes later makes the run running again.
        """
        while not self._closed.wait(min(self.stale_after_s / 4, 5.0)):
            self._retry_unsaved_ends()  # before the sweep: a run whose end is recorded is not made stale
            try:
                now = time.monotonic()
                running = [r.id for r in self.registry.runs.list("running", None, MAX_TRACKED_RUNS, 0)]
                with self._lock:
                    silent = [r for r in running if now - self._heard.get(r, self._started) >= self.stale_after_s]
                for run_id in self.registry.runs.mark_stale(silent):
                    log.warning("run %s is stale: its learner has said nothing of it for %.0f s",
                                run_id, self.stale_after_s)
            except Exception as exc:  # the sweep must outlive a busy database
                log.error("could not check for stale runs: %s", exc)

    def _retry_unsaved_ends(self) -> None:
        """Apply again the final statuses the registry refused (busy, failing over): a run must not stay
        running, then stale, with its robots held, because one write failed."""
        with self._lock:
            for run_id, (status, owner, tries) in list(self._unsaved_ends.items()):
                self._unsaved_ends.pop(run_id)
                self._take_or_keep(status, owner, tries + 1)

    def submit(self, run: RunRequest, run_id: str) -> None:
        self.scheduler.submit(run_id, run, self._hand_over_shared)

    def cancel(self, run_id: str) -> None:
        with self._lock:
            self._last_report.pop(run_id, None)
        self.session.put(run_cancel_key(run_id), b"")
        self.scheduler.wake()  # its robots are free

    def close(self) -> None:
        self._closed.set()
        self.scheduler.close()
        if self.fleet is not None:
            self.fleet.close()
        if self._status is not None:
            self._status.undeclare()
        self.session.close()

    def _hand_over_shared(self, run_id: str, request: RunSpec, robots: list[str]) -> None:
        """The job on the shared key, to a single learner that holds no token: the learner that acknowledges
        it becomes the run's. Statuses that overtake its acknowledgement are held until it is handled."""
        job = self.scheduler.assigner.job(request, run_id, robots, None)
        with self._lock:
            self._held[run_id] = {}
        try:
            learner = self.scheduler.assigner.ask(LEARNER_JOBS_KEY, job, None)
            with self._lock:
                self.registry.runs.assign_learner(run_id, learner)
                for status in self._held.pop(run_id).values():
                    self._take_or_keep(status, learner)
        finally:
            with self._lock:
                self._held.pop(run_id, None)

    def _on_status(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            status = parse_run_status(sample.payload.to_bytes())
        except InputError as exc:
            status, problem = None, str(exc)
        with self._lock:
            if status is None:
                self._warn_once(key, "ignoring a run status on %s: %s", key, problem)
            elif key != learner_status_key(status.learner, status.run_id):  # the key names who speaks, of what
                self._warn_once(key, "ignoring a status of learner %s for run %s put on %s", status.learner,
                                status.run_id, key)
            elif status.run_id in self._held:  # its acknowledgement is on the way: decided once it is handled
                self._hold(status)
            else:
                try:
                    owner = self.registry.runs.get(status.run_id).learner
                except NotFound:
                    self._warn_once(status.run_id, "a status for run %s, which this gateway does not know",
                                    status.run_id)
                    return
                except Exception as exc:  # in Zenoh's thread: nothing may escape; the learner says it again
                    log.error("could not look up run %s for its %s status: %s", status.run_id, status.status, exc)
                    return
                self._take_or_keep(status, owner)

    def _take_or_keep(self, status: RunStatus, owner: str | None, tries: int = 1) -> None:
        """(``_lock`` held) ``_take``; a final status the registry refuses is kept and tried again."""
        try:
            self._take(status, owner)
        except Exception as exc:
            final = status.status in ("succeeded", "failed", "cancelled") and tries < END_TRIES
            log.error("could not record the %s status of run %s%s: %s", status.status, status.run_id,
                      " (tried again shortly)" if final else "", exc)
            if final:
                remember(self._unsaved_ends, status.run_id, (status, owner, tries), MAX_RETRIED_ENDS)

    def _hold(self, status: RunStatus) -> None:
        held = self._held[status.run_id]
        if status.learner in held or len(held) < MAX_HELD_LEARNERS:
            held[status.learner] = status  # a learner's last word counts: statuses of one sender arrive in order
        else:
            self._warn_once(status.run_id, "ignoring statuses for run %s from learner %s: %d others came first",
                            status.run_id, status.learner, len(held))

    def _take(self, status: RunStatus, owner: str | None) -> None:
        """Apply a status if it comes from the run's learner, else ignore it (logged once per run)."""
        if status.learner != owner:
            self._warn_once(status.run_id, "ignoring statuses for run %s from learner %s: %s acknowledged it",
                            status.run_id, status.learner, owner or "no learner")
            return
        runs = self.registry.runs
        remember(self._heard, status.run_id, time.monotonic())
        if status.status == "interrupted":
            self._last_report.pop(status.run_id, None)
            runs.interrupt(status.run_id, status.iteration)
            return
        if status.status == "running":
            now = time.monotonic()
            if now - self._last_report.get(status.run_id, 0.0) >= PROGRESS_EVERY_S and status.total > 0:
                remember(self._last_report, status.run_id, now)
                runs.report_progress(status.run_id, min(status.iteration, status.total), status.total, status.theta)
            return
        self._last_report.pop(status.run_id, None)  # the run ends here
        if status.status == "succeeded":
            runs.report_progress(status.run_id, status.total, max(status.total, 1), status.theta)
            try:
                runs.finish(status.run_id, status.policy_id, None)
            except (NotFound, Conflict) as exc:  # the learner names a policy that is not this run's
                runs.finish(status.run_id, None, f"the learner reported success with a policy it cannot have: {exc}")
        elif status.status == "failed":
            runs.finish(status.run_id, None, status.error or "the learner failed")
        elif status.status == "cancelled":  # already so if the gateway asked; else the learner did
            runs.finish(status.run_id, None, "the learner cancelled the run")
        self.scheduler.wake()  # the run has ended: its robots are free

    def _warn_once(self, about: str, message: str, *args) -> None:
        """Log a warning the first time only for ``about`` (a run or key), so a flood cannot flood the log."""
        if about in self._warned:
            return
        remember(self._warned, about, None)
        log.warning(message, *args)


def remember(table: dict, key: str, value, most: int = MAX_TRACKED_RUNS) -> None:
    """``table[key] = value``, forgetting the oldest entry beyond ``most``: statuses come from the network."""
    table[key] = value
    if len(table) > most:
        del table[next(iter(table))]

