"""Runs that did not end: interrupted with their learner, or stale without reports; both resume or cancel."""

import pytest

from tendril.api.schemas import RunRequest
from tendril.api.storage import Conflict, open_registry

RUN = {"scenario": "planar", "robots": ["tendril-1"], "iterations": 100, "seed": 0, "executions": 1}


@pytest.fixture()
def runs(tmp_path):
    return open_registry(tmp_path / "registry.db").runs


def test_an_interrupted_run_resumes_on_its_next_report_or_is_cancelled(runs):
    run = runs.create(RunRequest(**RUN))
    runs.report_progress(run.id, 40, 100)
    assert runs.interrupt(run.id, 42) and runs.get(run.id).status == "interrupted"
    assert runs.get(run.id).iteration == 42
    assert runs.report_progress(run.id, 50, 100) and runs.get(run.id).status == "running"  # its learner is back
    runs.interrupt(run.id, 50)
    assert runs.cancel(run.id).status == "cancelled"
    assert not runs.interrupt(run.id, 60)  # an ended run stays ended
    with pytest.raises(Conflict, match="only runs not yet ended"):
        runs.cancel(run.id)


def test_only_running_runs_go_stale_and_a_report_brings_them_back(runs):
    running, queued, done = (runs.create(RunRequest(**RUN)) for _ in range(3))
    runs.report_progress(running.id, 10, 100)
    runs.report_progress(done.id, 10, 100)
    runs.finish(done.id, None, "failed for the test")
    assert runs.mark_stale([running.id, queued.id, done.id]) == [running.id]
    assert [runs.get(r.id).status for r in (running, queued, done)] == ["stale", "queued", "failed"]
    assert runs.report_progress(running.id, 20, 100) and runs.get(running.id).status == "running"
    assert [r.id for r in runs.list("running", None, 10, 0)] == [running.id]
