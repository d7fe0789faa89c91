"""The registry's stores keep to their own tables: storing a policy changes no run, only finish links one."""

import pytest
from tests.api.test_runs import RUN, wait_for
from tests.helpers.gateway import AUTH, train_policy
from tendril.api.schemas import RunRequest
from tendril.api.storage import Conflict


def runs_table(registry) -> list[tuple]:
    return registry.db.read("SELECT * FROM runs ORDER BY id")


def test_the_schema_links_tables_by_foreign_keys_only(registry):
    if registry.db.dialect == "sqlite":
        triggers = registry.db.read("SELECT name FROM sqlite_master WHERE type = 'trigger'")
    else:
        triggers = registry.db.read("SELECT tgname FROM pg_trigger WHERE NOT tgisinternal")
    assert triggers == []
    foreign_keys = {(table, target) for table in ("runs", "run_theta", "aliases", "tags", "checkpoints", "leases")
                    for target in foreign_key_targets(registry, table)}
    assert foreign_keys == {("runs", "policies"), ("run_theta", "runs"), ("aliases", "policies"),
                            ("tags", "policies"), ("checkpoints", "runs"), ("leases", "runs")}


def foreign_key_targets(registry, table: str) -> set[str]:
    from sqlalchemy import inspect

    return {fk["referred_table"] for fk in inspect(registry.db.engine).get_foreign_keys(table)}


def test_storing_a_policy_alone_changes_no_run(registry):
    queued = registry.runs.create(RunRequest(**RUN))
    running = registry.runs.create(RunRequest(**RUN))
    registry.runs.report_progress(running.id, 25, 200)
    before = runs_table(registry)

    meta, created = registry.policies.add(train_policy(seed=5, run_id=running.id))
    assert created and meta.run_id == running.id
    assert registry.policies.add(train_policy(seed=5, run_id=running.id))[1] is False  # the same again
    registry.policies.add(train_policy(seed=6, run_id=queued.id))
    registry.policies.add_tags(meta.id, ["candidate"])
    registry.aliases.set_alias("planar", "production", meta.id)
    assert runs_table(registry) == before  # the runs they name are as they were

    assert registry.runs.finish(running.id, meta.id, None) is True  # the one call that links a policy
    linked = registry.runs.get(running.id)
    assert linked.status == "succeeded" and linked.policy_id == meta.id
    assert registry.runs.get(queued.id) == queued


def test_finish_links_only_a_policy_naming_the_run(registry):
    run = registry.runs.create(RunRequest(**RUN))
    other, _ = registry.policies.add(train_policy(seed=7, run_id="another-run"))
    with pytest.raises(Conflict, match="comes from run 'another-run'"):
        registry.runs.finish(run.id, other.id, None)
    assert registry.runs.get(run.id) == run


def test_an_upload_over_rest_changes_no_run_and_the_learners_report_links_it(client, learners):
    learners[0].gate.clear()  # the in-process learner waits at its first report
    registry = client.app.state.registry
    run = client.post("/runs", json=RUN, headers=AUTH).json()
    wait_for(client, run["id"], {"running"})  # held at its first report: nothing else writes the run
    held = registry.runs.get(run["id"])
    before = runs_table(registry)

    reply = client.post("/policies", content=train_policy(seed=5, run_id=run["id"]).model_dump_json(),
                        headers={**AUTH, "Content-Type": "application/json"})
    assert reply.status_code == 201
    assert runs_table(registry) == before and registry.runs.get(run["id"]) == held

    assert registry.runs.finish(run["id"], reply.json()["id"], None) is True  # as the dispatcher does
    done = client.get(f"/runs/{run['id']}").json()
    assert done["status"] == "succeeded" and done["policy_id"] == reply.json()["id"]
    learners[0].gate.set()
