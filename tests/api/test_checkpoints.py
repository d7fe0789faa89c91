"""PUT and GET /runs/{id}/checkpoint: only the run's assignee's count, the newest is kept, the size is bounded."""

import pytest
from tests.helpers.gateway import AUTH

from tendril.api.schemas import RunRequest
from tendril.api.settings import MIB
from tendril.run_checkpoint import LEARNER_HEADER, MAX_CHECKPOINT_BYTES, CheckpointExecution, RunCheckpoint

UPLOAD_TOKEN = "learners-upload-token"


def checkpoint(run_id: str, learner: str, seq: int, iteration: int = 5) -> bytes:
    agent = {"state": 3, "action": 1, "iteration": iteration, "theta": [0.5, 1.0, -2.0], "w": [0.1] * 3}
    live = CheckpointExecution(index=0, start_state=3, robot="tendril-1", agent=agent, history=[[0.5, 1.0, -2.0]])
    return RunCheckpoint(run_id=run_id, learner=learner, seq=seq, incarnation=2, config={"run_id": run_id},
                         done=[], live=[live]).to_json()


@pytest.fixture()
def assigned(make_client):
    """A gateway that knows a learner's upload token, and a run assigned to learner l1."""
    client = make_client(api_upload_token=UPLOAD_TOKEN, api_max_body_bytes=32 * MIB)
    registry = client.app.state.registry
    run = registry.runs.create(RunRequest(scenario="planar", robots=["tendril-1"], iterations=10))
    assert registry.runs.assign_learner(run.id, "l1")
    return client, run.id


def put(client, run_id: str, body: bytes, learner: str | None = "l1", token: str = UPLOAD_TOKEN):
    headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/json"}
    if learner is not None:
        headers[LEARNER_HEADER] = learner
    return client.put(f"/runs/{run_id}/checkpoint", content=body, headers=headers)


def test_the_assignees_newest_checkpoint_is_kept_and_served_as_sent(assigned):
    client, run_id = assigned
    assert client.get(f"/runs/{run_id}/checkpoint", headers=AUTH).status_code == 404  # none yet
    second = checkpoint(run_id, "l1", 2)
    answer = put(client, run_id, second)
    assert answer.status_code == 200, answer.text
    assert answer.json() == {"run_id": run_id, "seq": 2, "stored": True}
    older = put(client, run_id, checkpoint(run_id, "l1", 1, iteration=9))
    assert older.json() == {"run_id": run_id, "seq": 2, "stored": False}  # an older one changes nothing
    served = client.get(f"/runs/{run_id}/checkpoint", headers=AUTH)
    assert served.content == second and served.headers["X-Tendril-Checkpoint-Seq"] == "2"
    assert put(client, run_id, checkpoint(run_id, "l1", 3)).json()["stored"] is True
    assert client.get(f"/runs/{run_id}/checkpoint").headers["X-Tendril-Checkpoint-Seq"] == "3"


def test_only_the_runs_assignee_may_leave_a_checkpoint(assigned):
    client, run_id = assigned
    other = put(client, run_id, checkpoint(run_id, "l2", 1), learner="l2")
    assert other.status_code == 409 and "assigned to l1, not to l2" in other.json()["detail"]
    # the header is checked against the body too: a body that names another learner or run is refused
    assert put(client, run_id, checkpoint(run_id, "l2", 1)).status_code == 422
    assert put(client, run_id, checkpoint("another-run", "l1", 1)).status_code == 422
    assert put(client, run_id, checkpoint(run_id, "l1", 1), learner=None).status_code == 422  # no header
    assert put(client, run_id, checkpoint(run_id, "l1", 1), learner="l/*").status_code == 422
    assert client.get(f"/runs/{run_id}/checkpoint").status_code == 404  # none of those was kept


@pytest.mark.parametrize("body, status", [(b"{", 422), (b'{"run_id": "x"}', 422), (b"", 422)])
def test_a_checkpoint_that_is_not_one_is_refused(assigned, body, status):
    client, run_id = assigned
    assert put(client, run_id, body).status_code == status


def test_a_checkpoint_over_the_bound_is_refused_before_it_is_read(assigned):
    client, run_id = assigned
    answer = put(client, run_id, b" " * (MAX_CHECKPOINT_BYTES + 1))
    assert answer.status_code == 413 and str(MAX_CHECKPOINT_BYTES) in answer.json()["detail"]


def test_checkpoints_need_a_write_or_upload_token_and_go_when_the_run_ends(assigned):
    client, run_id = assigned
    assert put(client, run_id, checkpoint(run_id, "l1", 1), token="wrong").status_code == 403
    assert put(client, run_id, checkpoint(run_id, "l1", 1), token=AUTH["Authorization"][7:]).status_code == 200
    assert put(client, "no-such-run", checkpoint("no-such-run", "l1", 1)).status_code == 404
    client.post(f"/runs/{run_id}/cancel", headers=AUTH)
    assert client.get(f"/runs/{run_id}/checkpoint").status_code == 404  # dropped with the run
    assert put(client, run_id, checkpoint(run_id, "l1", 2)).status_code == 409  # an ended run keeps none
