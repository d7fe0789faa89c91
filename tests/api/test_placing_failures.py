"""Placement and failover when things go wrong half way: a learner that died unseen, a send that raises
what is not a RuntimeError, a learner that never answers, another gateway that moved the run meanwhile,
a final status the registry could not take. Over a stand-in Zenoh session (tests/api/fake_zenoh.py)."""

import threading

import pytest

from tendril.api import placing, zenoh_dispatch
from tendril.api.assignment import Assigner
from tendril.api.fleet import LiveLearners
from tendril.api.placing import Scheduler
from tendril.api.schemas import RunRequest
from tendril.wire import RunStatus, learner_jobs_key, learner_status_key, learner_token_key
from tests.api.fake_zenoh import FakeSession, acknowledged, sample

RUN = {"scenario": "planar", "robots": ["tendril-1"], "iterations": 100, "seed": 0, "executions": 1}


def scheduler_over(registry, session) -> Scheduler:
    """A scheduler whose passes the test runs itself (its thread is not started)."""
    scheduler = Scheduler(registry)
    scheduler.fleet = LiveLearners(session, scheduler.learner_changed)
    scheduler.assigner = Assigner(registry, session, scheduler.fleet, job_timeout_s=0.1)
    return scheduler


def queued_run(registry, robot: str = "tendril-1"):
    return registry.runs.create(RunRequest(**{**RUN, "robots": [robot]}))


def test_the_stale_runs_of_a_learner_never_seen_alive_are_failed_over(registry, monkeypatch):
    monkeypatch.setattr(placing, "DEPARTURE_GRACE_S", 0.0)
    stale, reporting = queued_run(registry), queued_run(registry, "tendril-2")
    for run, learner in ((stale, "died-unseen"), (reporting, "tokenless")):
        assert not registry.leases.acquire(run.id, list(run.request.robots))
        assert registry.runs.assign_learner(run.id, learner)
        registry.runs.report_progress(run.id, 1, 100)
    assert registry.runs.mark_stale([stale.id]) == [stale.id]
    session = FakeSession(tokens={"alive"}, answer=acknowledged("alive"))
    scheduler_over(registry, session)._fail_over()
    assert registry.runs.get(stale.id).learner == "alive"
    assert [(key, job.run_id) for key, job in session.sent] == [(learner_jobs_key("alive"), stale.id)]
    assert registry.runs.get(reporting.id).learner == "tokenless"  # still reporting: left alone


def test_a_send_that_raises_anything_puts_the_run_back_and_the_pass_goes_on(registry):
    def broken(key, job):
        raise OSError("the session is closed")  # as zenoh.ZError: not a RuntimeError

    first, second = queued_run(registry), queued_run(registry, "tendril-2")
    session = FakeSession(tokens={"alive"}, answer=broken)
    scheduler_over(registry, session)._place_queued()
    assert [job.run_id for _, job in session.sent] == [first.id, second.id]  # the second was tried too
    for run in (first, second):
        after = registry.runs.get(run.id)
        assert (after.status, after.learner) == ("queued", None)
        assert "the session is closed" in after.queued_reason
    assert registry.leases.held_by(first.id) == ["tendril-1"]  # it keeps its robots for the next try


def test_a_learner_that_did_not_answer_is_passed_over_for_the_next_runs(registry):
    first = queued_run(registry)
    session = FakeSession(tokens={"a-silent", "b-answers"},
                          answer=lambda key, job: [] if "a-silent" in key else acknowledged("b-answers")(key, job))
    scheduler = scheduler_over(registry, session)
    scheduler._place_queued()  # a-silent has the fewest runs (ties: the first id), and says nothing
    assert registry.runs.get(first.id).learner is None
    scheduler._place_queued()
    assert [key for key, _ in session.sent] == [learner_jobs_key("a-silent"), learner_jobs_key("b-answers")]
    assert registry.runs.get(first.id).learner == "b-answers"


def test_no_answer_does_not_undo_another_gateways_failover(registry):
    run = queued_run(registry)

    def moved_meanwhile(key, job):  # gateway B moves the run while this one waits for an answer
        assert registry.runs.reassign(run.id, "slow", "taker")
        return []

    scheduler_over(registry, FakeSession(tokens={"slow"}, answer=moved_meanwhile))._place_queued()
    assert registry.runs.get(run.id).learner == "taker"


def test_a_token_that_went_while_it_was_asked_for_stays_gone(registry):
    session = FakeSession()
    fleet = LiveLearners(session, lambda learner, alive: None)
    fleet._update(learner_token_key("l1"), True)

    class Late:  # the router's answer lists l1, whose DELETE arrived after the query began
        def __iter__(self):
            fleet._on_token(type("S", (), {"key_expr": learner_token_key("l1"), "kind": "DELETE"})())
            yield type("R", (), {"ok": type("O", (), {"key_expr": learner_token_key("l1")})()})()

    session.liveliness = lambda: type("L", (), {"get": lambda *a, **k: Late()})()
    fleet.refresh(0.1)
    assert fleet.alive() == set()


@pytest.fixture()
def dispatcher_over(registry, monkeypatch):
    made = []

    def make(session):
        monkeypatch.setattr(zenoh_dispatch, "open_session", lambda *a, **k: session)
        made.append(zenoh_dispatch.ZenohDispatcher(registry, None, job_timeout_s=0.1))
        return made[-1]

    yield make
    for dispatcher in made:
        dispatcher.close()


def test_a_final_status_the_registry_refused_is_applied_again(registry, dispatcher_over, monkeypatch):
    run = queued_run(registry)
    assert registry.runs.assign_learner(run.id, "l1")
    dispatcher = dispatcher_over(FakeSession())
    real_finish, calls = registry.runs.finish, []

    def busy_once(*args):
        calls.append(args)
        if len(calls) == 1:
            raise RuntimeError("database is locked")
        return real_finish(*args)

    monkeypatch.setattr(registry.runs, "finish", busy_once)
    failed = RunStatus(run_id=run.id, learner="l1", status="failed", iteration=0, total=100, error="boom")
    dispatcher._on_status(sample(learner_status_key("l1", run.id), failed.to_json()))  # must not raise
    assert registry.runs.get(run.id).status == "queued"
    dispatcher._retry_unsaved_ends()
    assert (registry.runs.get(run.id).status, registry.runs.get(run.id).error) == ("failed", "boom")


def test_a_gateway_that_cannot_start_leaves_no_session_nor_thread(registry, dispatcher_over):
    session = FakeSession(fail_subscriber=True)
    with pytest.raises(RuntimeError, match="refused the subscriber"):
        dispatcher_over(session)
    assert session.closed
    assert not any(t.name == "run-scheduler" and t.is_alive() for t in threading.enumerate())
