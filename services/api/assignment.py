"""Where a run goes: its robots leased, one live learner chosen, the assignment recorded, the job sent.

Every step that two gateways could race on is a compare-and-set in the registry, so that with several
gateways on one database a run still starts once: the robots' leases are all-or-none
(``leases.acquire``), the learner is set only on a run that has none (``runs.assign_learner``) or
still has the dead one (``runs.reassign``), and the job is sent only by the gateway whose write won.
A run that cannot start (its robots are held, no learner is alive) stays ``queued`` with the reason,
and the dispatcher tries again as leases are released and learners come.
"""

from __future__ import annotations

import json
import logging
import time

from tendril.errors import InputError
from tendril.files import load_builtin_scenario
from tendril.policy_file import PolicyFile
from tendril.robot_client import serving_robots, set_link_profile
from tendril.wire import TrainJob, learner_jobs_key, parse_job_accepted

from .fleet import LiveLearners
from .schemas import RunSpec
from .storage import Registry

log = logging.getLogger("tendril.api")
NO_LIVE_LEARNER = "no live learner"
SERVING_TTL_S = 1.0
SILENT_BACKOFF_S = 30.0  # a learner that did not answer a job is not sent another for this long


class Refused(RuntimeError):
    """The learner answered the job with an error: sending it again changes nothing."""


class NoAnswer(RuntimeError):
    """Nobody answered the job in time: the learner may be gone, or busy starting."""


class Assigner:
    def __init__(self, registry: Registry, session, fleet: LiveLearners, job_timeout_s: float):
        self.registry, self.session, self.fleet, self.job_timeout_s = registry, session, fleet, job_timeout_s
        self._serving_cache: dict[str, tuple[float, list[str]]] = {}
        self._silent_until: dict[str, float] = {}  # learner -> until when it is passed over (monotonic)

    def silent(self, learner: str) -> None:
        """The learner did not answer a job: pass it over for SILENT_BACKOFF_S (each try blocks job_timeout_s)."""
        now = time.monotonic()
        self._silent_until = {k: t for k, t in self._silent_until.items() if t > now}  # bounded by the live ones
        if len(self._silent_until) < 4096:
            self._silent_until[learner] = now + SILENT_BACKOFF_S

    def answering(self, learners: set[str]) -> set[str]:
        """Of ``learners``, those not passed over after leaving a job unanswered."""
        now = time.monotonic()
        return {learner for learner in learners if self._silent_until.get(learner, 0.0) <= now}

    def lease(self, run_id: str, request: RunSpec) -> tuple[list[str], str | None]:
        """The robots the run now holds, or ([], why it cannot have them). Named robots are taken all or none;
        ``robots: []`` takes the free robots serving the scenario, as many as the run has executions."""
        if request.robots:
            wanted = list(request.robots)
        else:
            held = self.registry.leases.held_by(run_id)
            if held:  # a run that went back to the queue keeps its robots
                return held, None
            try:
                serving = self._serving(request.scenario)
            except InputError as exc:
                return [], f"no robot serves scenario {request.scenario!r} yet ({exc})"
            holders = self.registry.leases.holders()
            wanted = [robot for robot in serving if holders.get(robot, run_id) == run_id][:request.executions]
            if not wanted:
                return [], "every robot serving scenario {!r} is held: {}".format(
                    request.scenario, held_by_text({robot: holders[robot] for robot in serving}))
        conflicts = self.registry.leases.acquire(run_id, wanted)
        if conflicts:
            return [], held_by_text(conflicts)
        return wanted, None

    def _serving(self, scenario: str) -> list[str]:
        """The robots serving a built-in scenario, asked at most once a SERVING_TTL_S (discovery is a query
        with a timeout, and a pass over the queue may ask for many runs of one scenario)."""
        asked, robots = self._serving_cache.get(scenario, (-SERVING_TTL_S, []))
        if time.monotonic() - asked >= SERVING_TTL_S:
            robots = serving_robots(self.session, load_builtin_scenario(scenario))
            self._serving_cache[scenario] = (time.monotonic(), robots)  # keys: built-in scenarios only
        return robots

    def least_loaded(self, learners: set[str]) -> str:
        """The live learner with the fewest active runs (ties: the first id), from the registry, which every
        gateway shares."""
        load = self.registry.runs.active_by_learner()
        return min(learners, key=lambda learner: (load.get(learner, 0), learner))

    def job(self, request: RunSpec, run_id: str, robots: list[str], learner: str | None) -> TrainJob:
        """The run as a learner is sent it: the shared run fields as they were asked, its leased robots
        when it named none, and the assignee."""
        theta0 = None
        if request.warm_start is not None:
            stored = self.registry.policies.get(int(request.warm_start))
            theta0 = PolicyFile.model_validate_json(stored.body).theta
        fields = {**request.run_fields(), "robots": list(request.robots) or robots}
        return TrainJob(**fields, run_id=run_id, scenario=request.scenario, theta0=theta0, learner=learner,
                        warm_start_from=None if request.warm_start is None else str(request.warm_start))

    def set_links(self, robots: list[str], profile: str) -> None:
        """Set the run's link_profile on its robots (learners may not); RuntimeError names the robot that did not."""
        try:
            set_link_profile(self.session, robots, profile, timeout_s=self.job_timeout_s)
        except InputError as exc:  # it names the robot and the profile
            raise RuntimeError(str(exc)) from None

    def send(self, job: TrainJob, learner: str) -> None:
        """The job to its assignee's own key; Refused or NoAnswer unless that learner acknowledges it."""
        self.ask(learner_jobs_key(learner), job, learner)

    def ask(self, key: str, job: TrainJob, learner: str | None) -> str:
        """The job as a query on ``key``; the id of the learner that acknowledged it, which must be ``learner``
        if one is named. Refused when the answer is an error or another's, NoAnswer when there is none."""
        for reply in self.session.get(key, payload=job.to_json(), timeout=self.job_timeout_s):
            if reply.ok is None:
                raise Refused(refusal(reply.err.payload.to_bytes()))
            try:
                ack = parse_job_accepted(reply.ok.payload.to_bytes())
            except InputError as exc:
                raise Refused(str(exc)) from None
            if ack.accepted != job.run_id or learner not in (None, ack.learner):
                raise Refused(f"learner {ack.learner} acknowledged run {ack.accepted!r} on {key}, "
                              f"not {learner or 'a learner'} run {job.run_id!r}")
            return ack.learner
        if learner is None:
            raise NoAnswer(f"no learner answered on {key}; is `tendril learner` running?")
        raise NoAnswer(f"learner {learner} did not answer on {key} within {self.job_timeout_s:g} s")

    def fail_over(self, dead: str) -> None:
        """Hand every active run of a learner that is gone to a live one, from its checkpoint; with none
        alive, the run goes back to the queue (its robots stay leased) until one comes."""
        for run in self.registry.runs.active_of(dead):
            try:
                self._fail_over_run(run, dead)
            except Exception as exc:  # one run's trouble must not keep the others where they are
                log.error("run %s of gone learner %s could not be moved: %s", run.id, dead, exc)
                try:  # back to the queue, if still the dead one's: placing it says what is wrong, or starts it
                    requeue(self.registry, run.id, dead, f"learner {dead} is gone; moving the run failed: {exc}")
                except Exception as again:
                    log.error("run %s stays with gone learner %s for now: %s", run.id, dead, again)

    def _fail_over_run(self, run, dead: str) -> None:
        """One run of ``dead`` to the least loaded answering learner, or back to the queue."""
        live = self.answering(self.fleet.alive() - {dead})
        if not live and run.status == "interrupted":
            return  # it stopped cleanly and resumes when its learner starts again, or another comes
        if not live:
            if requeue(self.registry, run.id, dead, NO_LIVE_LEARNER):
                log.warning("run %s waits: its learner %s is gone and no other is alive", run.id, dead)
            return
        taker = self.least_loaded(live)
        robots = self.registry.leases.held_by(run.id) or list(run.request.robots)
        job = self.job(run.request, run.id, robots, taker)  # before the move: it may raise
        if not self.registry.runs.reassign(run.id, dead, taker):
            return  # another gateway has moved it, or it ended meanwhile
        log.warning("learner %s is gone: run %s goes to learner %s", dead, run.id, taker)
        try:
            self.send(job, taker)
        except Exception as exc:  # whatever it was, the run must not stay with a learner that lacks it
            if isinstance(exc, NoAnswer):
                self.silent(taker)
            requeue(self.registry, run.id, taker, f"learner {taker} did not take it over: {exc}")


def requeue(registry: Registry, run_id: str, old: str | None, reason: str) -> bool:
    """The run back to ``queued`` without a learner, if ``old`` still has it (a compare-and-set)."""
    return registry.runs.requeue(run_id, old, reason)


def held_by_text(holders: dict[str, str]) -> str:
    """'robot r1 is held by run X; ...', the reason a run waits for its robots."""
    return "; ".join(f"robot {robot} is held by run {run}" for robot, run in sorted(holders.items()))


def refusal(payload: bytes) -> str:
    """The learner's reason for refusing a job, from its error reply."""
    try:
        return str(json.loads(payload)["error"])
    except (ValueError, KeyError, TypeError):
        return "the learner refused the run"
