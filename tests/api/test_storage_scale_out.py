"""The stores of the scale-out work, on SQLite and on PostgreSQL: checkpoints, robot leases, the runs'
assigned learners (compare-and-set), why a queued run waits, and 4-component theta."""

import pytest

from tendril.api.schemas import RunRequest
from tendril.api.storage import MAX_CHECKPOINT_BYTES, Conflict, NotFound
from tendril.errors import InputError

RUN = {"scenario": "planar", "robots": ["tendril-1"], "iterations": 100, "seed": 0, "executions": 1}


def new_run(registry):
    return registry.runs.create(RunRequest(**RUN))


def test_a_checkpoint_keeps_only_the_newest_seq(registry):
    run = new_run(registry)
    assert registry.checkpoints.get(run.id) is None
    assert registry.checkpoints.put(run.id, 3, b"third") is True
    assert registry.checkpoints.put(run.id, 2, b"second, late") is False  # an older one arriving late
    assert registry.checkpoints.put(run.id, 3, b"third again") is False  # not newer either
    kept = registry.checkpoints.get(run.id)
    assert (kept.run_id, kept.seq, kept.body) == (run.id, 3, b"third") and kept.updated_at
    assert registry.checkpoints.put(run.id, 7, b"\x00\xff" * 10) is True
    assert registry.checkpoints.get(run.id).body == b"\x00\xff" * 10  # bytes as they came
    registry.checkpoints.delete(run.id)
    assert registry.checkpoints.get(run.id) is None
    assert registry.checkpoints.put(run.id, 1, b"after a delete") is True


def test_a_checkpoint_needs_an_active_run_and_a_bounded_body(registry):
    with pytest.raises(NotFound, match="no run with id 'nope'"):
        registry.checkpoints.put("nope", 1, b"x")
    run = new_run(registry)
    with pytest.raises(InputError, match=f"over the {MAX_CHECKPOINT_BYTES} allowed"):
        registry.checkpoints.put(run.id, 1, b"x" * (MAX_CHECKPOINT_BYTES + 1))
    with pytest.raises(InputError, match="seq -1"):
        registry.checkpoints.put(run.id, -1, b"x")
    assert registry.checkpoints.put(run.id, 1, b"x" * MAX_CHECKPOINT_BYTES)  # the bound itself fits
    registry.runs.finish(run.id, None, "the robot fell over")
    assert registry.checkpoints.get(run.id) is None  # gone with the run
    with pytest.raises(Conflict, match="has already failed"):
        registry.checkpoints.put(run.id, 2, b"late")


def test_leases_are_all_or_none_and_idempotent(registry):
    first, second = new_run(registry), new_run(registry)
    assert registry.leases.acquire(first.id, ["r2", "r1"]) == {}
    assert registry.leases.acquire(first.id, ["r1", "r2"]) == {}  # held already: nothing to do
    assert registry.leases.acquire(second.id, ["r3", "r2"]) == {"r2": first.id}
    assert registry.leases.held_by(second.id) == []  # r3 was free, but none is taken when one is held
    assert registry.leases.holders() == {"r1": first.id, "r2": first.id}
    assert registry.leases.acquire(second.id, ["r3"]) == {}
    assert registry.leases.held_by(first.id) == ["r1", "r2"] and registry.leases.held_by(second.id) == ["r3"]
    assert registry.leases.release(first.id) == ["r1", "r2"]
    assert registry.leases.release(first.id) == []
    assert registry.leases.acquire(second.id, ["r1"]) == {}
    assert registry.leases.holders() == {"r1": second.id, "r3": second.id}


@pytest.mark.parametrize("end", ["finish", "fail", "cancel"])
def test_a_run_that_ends_lets_go_of_its_robots_and_its_checkpoint(registry, end):
    run, other = new_run(registry), new_run(registry)
    registry.leases.acquire(run.id, ["r1", "r2"])
    registry.leases.acquire(other.id, ["r3"])
    registry.checkpoints.put(run.id, 1, b"state")
    registry.checkpoints.put(other.id, 1, b"other state")
    if end == "cancel":
        registry.runs.cancel(run.id)
    else:
        registry.runs.finish(run.id, None, None if end == "finish" else "boom")
    assert registry.leases.holders() == {"r3": other.id} and registry.checkpoints.get(run.id) is None
    assert registry.checkpoints.get(other.id).body == b"other state"  # the other run's are untouched
    with pytest.raises(Conflict, match="can hold no robot"):
        registry.leases.acquire(run.id, ["r1"])
    with pytest.raises(NotFound):
        registry.leases.acquire("nope", ["r1"])


def test_reassign_is_a_compare_and_set_of_the_assigned_learner(registry):
    run = new_run(registry)
    assert registry.runs.reassign(run.id, "l1", "l2") is False  # it has no learner yet
    assert registry.runs.reassign(run.id, None, "l1") is True
    assert registry.runs.reassign(run.id, None, "l2") is False  # l1 has it now
    assert registry.runs.reassign(run.id, "l1", "l2") is True and registry.runs.get(run.id).learner == "l2"
    assert registry.runs.reassign(run.id, "l1", "l3") is False  # a second gateway failing over l1 too: lost
    registry.runs.finish(run.id, None, "stopped")
    assert registry.runs.reassign(run.id, "l2", "l3") is False and registry.runs.get(run.id).learner == "l2"
    with pytest.raises(NotFound):
        registry.runs.reassign("nope", None, "l1")


def test_requeue_puts_a_run_back_unassigned_with_its_reason(registry):
    run = new_run(registry)
    registry.runs.assign_learner(run.id, "l1")
    registry.runs.report_progress(run.id, 10, 100)
    registry.leases.acquire(run.id, ["r1"])
    assert registry.runs.requeue(run.id, "l2", "no live learner") is False  # not l2's
    assert registry.runs.requeue(run.id, "l1", "no live learner") is True
    back = registry.runs.get(run.id)
    assert (back.status, back.learner, back.queued_reason, back.iteration) == ("queued", None, "no live learner", 10)
    assert registry.leases.held_by(run.id) == ["r1"]  # it keeps its robots
    assert registry.runs.assign_learner(run.id, "l3") is True


def test_learners_load_counts_active_runs_only(registry):
    runs = [new_run(registry) for _ in range(4)]
    for run, learner in zip(runs, ["l1", "l1", "l2", "l2"]):
        registry.runs.assign_learner(run.id, learner)
    new_run(registry)  # unassigned: counted for nobody
    registry.runs.finish(runs[3].id, None, "done badly")
    assert registry.runs.active_by_learner() == {"l1": 2, "l2": 1}
    assert [r.id for r in registry.runs.active_of("l1")] == [runs[0].id, runs[1].id]  # oldest first
    assert [r.id for r in registry.runs.active_of("l2")] == [runs[2].id]
    assert registry.runs.active_of("l9") == []


def test_a_queued_run_says_why_it_waits_until_it_runs(registry):
    run = new_run(registry)
    registry.runs.set_queued_reason(run.id, "robot-1 is held by run X")
    assert registry.runs.get(run.id).queued_reason == "robot-1 is held by run X"
    assert registry.runs.list(None, None, 10, 0)[0].queued_reason == "robot-1 is held by run X"
    registry.runs.set_queued_reason(run.id, None)
    assert registry.runs.get(run.id).queued_reason is None
    registry.runs.set_queued_reason(run.id, "waiting " * 1000)
    assert len(registry.runs.get(run.id).queued_reason) == 500  # bounded
    registry.runs.report_progress(run.id, 1, 100)
    assert registry.runs.get(run.id).queued_reason is None  # running: it waits no more
    with pytest.raises(NotFound):
        registry.runs.set_queued_reason("nope", "x")


def test_theta_history_keeps_3_or_4_components_as_reported(registry):
    three, four = new_run(registry), new_run(registry)
    registry.runs.report_progress(three.id, 1, 100, (1.0, 2.0, 3.0))
    registry.runs.report_progress(four.id, 1, 100, (1.0, 2.0, 3.0, 0.25))
    registry.runs.report_progress(four.id, 2, 100, (1.5, 2.5, 3.5, -0.125))
    assert registry.runs.theta_history(three.id) == ([1], [(1.0, 2.0, 3.0)])
    assert registry.runs.theta_history(four.id) == ([1, 2], [(1.0, 2.0, 3.0, 0.25), (1.5, 2.5, 3.5, -0.125)])
    for bad in [(1.0, 2.0), (1.0, 2.0, 3.0, 4.0, 5.0), (1.0, 2.0, 3.0, float("nan"))]:
        with pytest.raises(ValueError, match="3 finite numbers"):
            registry.runs.report_progress(three.id, 2, 100, bad)
    assert registry.runs.get(three.id).iteration == 1  # refused whole


def test_runs_list_newest_first_and_filters(registry):
    made = [new_run(registry) for _ in range(5)]
    assert [r.id for r in registry.runs.list(None, None, 10, 0)] == [r.id for r in reversed(made)]
    assert [r.id for r in registry.runs.list(None, None, 2, 1)] == [made[3].id, made[2].id]
    registry.runs.report_progress(made[1].id, 1, 100)
    assert [r.id for r in registry.runs.list("running", "planar", 10, 0)] == [made[1].id]
    assert registry.runs.list(None, "other-scenario", 10, 0) == []
