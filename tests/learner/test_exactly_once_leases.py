"""Robots reserved per run: a run whose robot is held waits queued, saying why, and starts once it is free;
``robots: []`` takes the free robots of its scenario only."""

from tendril.processes import ProcessGroup
from tests.learner.test_exactly_once import Fleet


def test_a_run_whose_robot_is_held_waits_with_its_reason_then_runs(endpoint, tmp_path):
    with ProcessGroup(tmp_path / "logs") as group:
        fleet = Fleet(group, endpoint, tmp_path, ["lessee"])
        first = fleet.post(robots=["clear-1"], iterations=3000, seed=2)
        fleet.wait(first["id"], lambda run: run["status"] == "running")
        second = fleet.post(robots=["clear-1", "clear-2"], iterations=100, seed=3)
        reason = f"robot clear-1 is held by run {first['id']}"
        assert (second["status"], second["queued_reason"], second["learner"]) == ("queued", reason, None)
        listed = fleet.client.get("/runs", params={"status": "queued"}).json()["runs"]
        assert [(run["id"], run["queued_reason"]) for run in listed] == [(second["id"], reason)]

        first_done = fleet.finished(first["id"])
        second_done = fleet.finished(second["id"])
    assert first_done["status"] == second_done["status"] == "succeeded", (first_done, second_done)
    assert second_done["queued_reason"] is None
    assert second_done["started_at"] >= first_done["finished_at"]  # never on the robot at the same time


def test_a_run_naming_no_robots_takes_only_free_ones(endpoint, tmp_path):
    with ProcessGroup(tmp_path / "logs") as group:
        fleet = Fleet(group, endpoint, tmp_path, ["picker"])
        holder = fleet.post(robots=["clear-1"], iterations=200_000, seed=1)
        try:
            fleet.wait(holder["id"], lambda run: run["status"] == "running")
            anywhere = fleet.post(robots=[], iterations=100, seed=4, executions=2)
            done = fleet.finished(anywhere["id"])
            assert done["status"] == "succeeded", done
            robots = fleet.client.get(f"/policies/{done['policy_id']}").json()["policy"]["provenance"]["robot"]
        finally:
            fleet.client.post(f"/runs/{holder['id']}/cancel")
    assert robots and "clear-1" not in robots and set(robots) <= {"clear-2", "slow-1", "slow-2"}
