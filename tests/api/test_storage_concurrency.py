"""Several gateways' stores on one database at once (one Registry each, threads racing), on SQLite and
PostgreSQL: versions stay gapless and unique, a robot goes to one run, a failover to one learner."""

import threading
from collections.abc import Callable

import pytest

from tendril.api.schemas import RunRequest
from tendril.api.storage import open_registry

GATEWAYS, EACH = 3, 6
RUN = RunRequest(scenario="planar", robots=["tendril-1"], iterations=100)


@pytest.fixture()
def gateways(registry_location):
    opened = [open_registry(registry_location) for _ in range(GATEWAYS)]
    yield opened
    for registry in opened:
        registry.close()


def race(calls: list[Callable[[], object]]) -> list[object]:
    """Run the calls in threads released together; their results in call order (an exception fails the test)."""
    start, results, errors = threading.Barrier(len(calls)), [None] * len(calls), []

    def run(i: int) -> None:
        start.wait()
        try:
            results[i] = calls[i]()
        except Exception as exc:
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(calls))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    return results


def distinct(policy, i: int):
    return policy.model_copy(update={"provenance": policy.provenance.model_copy(update={"run_id": f"run-{i}"})})


def test_concurrent_uploads_through_several_gateways_are_numbered_without_gap(gateways, policy):
    uploads = [distinct(policy, i) for i in range(GATEWAYS * EACH)]
    stored = race([lambda g=gateways[i % GATEWAYS], p=p: g.policies.add(p) for i, p in enumerate(uploads)])
    assert all(created for _, created in stored)
    assert sorted(meta.version for meta, _ in stored) == list(range(1, GATEWAYS * EACH + 1))
    # the same policy through every gateway at once: stored once, the others get that one back
    again = race([lambda g=g: g.policies.add(distinct(policy, 1000)) for g in gateways])
    assert sorted(created for _, created in again) == [False] * (GATEWAYS - 1) + [True]
    assert len({meta.id for meta, _ in again}) == 1 and again[0][0].version == GATEWAYS * EACH + 1


def test_concurrent_run_creation_keeps_one_order(gateways):
    made = race([lambda g=gateways[i % GATEWAYS]: g.runs.create(RUN) for i in range(GATEWAYS * EACH)])
    listed = gateways[0].runs.list(None, None, 100, 0)
    assert sorted(r.id for r in listed) == sorted(r.id for r in made)
    assert [r.id for r in gateways[1].runs.list(None, None, 100, 0)] == [r.id for r in listed]


def test_a_robot_wanted_by_several_runs_at_once_goes_to_one(gateways):
    runs = [gateways[0].runs.create(RUN) for _ in range(GATEWAYS * 2)]
    answers = race([lambda g=gateways[i % GATEWAYS], r=r: g.leases.acquire(r.id, ["r1", "r2"])
                    for i, r in enumerate(runs)])
    winners = [run.id for run, answer in zip(runs, answers) if answer == {}]
    assert len(winners) == 1
    assert all(answer == {"r1": winners[0], "r2": winners[0]} for answer in answers if answer)
    assert gateways[2].leases.holders() == {"r1": winners[0], "r2": winners[0]}


def test_a_failover_by_several_gateways_at_once_moves_the_run_once(gateways):
    run = gateways[0].runs.create(RUN)
    gateways[0].runs.assign_learner(run.id, "dead-learner")
    moved = race([lambda g=gateways[i % GATEWAYS], i=i: g.runs.reassign(run.id, "dead-learner", f"learner-{i}")
                  for i in range(GATEWAYS * 2)])
    assert moved.count(True) == 1
    assert gateways[1].runs.get(run.id).learner == f"learner-{moved.index(True)}"
