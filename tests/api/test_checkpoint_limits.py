"""What bounds a checkpoint PUT: the upload slots it shares with policy uploads, a body limit that lets the
largest checkpoint through, seq within the registry's range (422, not 500), and a run that ended meanwhile."""

import anyio

from tendril.api.limits import RequestGate
from tendril.api.settings import ApiSettings
from tendril.api.storage.checkpoints import CheckpointStore
from tendril.run_checkpoint import MAX_CHECKPOINT_BYTES
from tests.api.test_checkpoints import assigned, checkpoint, put  # noqa: F401 (the fixture)
from tests.helpers.gateway import TOKEN


def through_gate(gate: RequestGate, method: str, path: str) -> int:
    """The status the gate (or the app behind it) answers METHOD PATH with."""
    sent: list[dict] = []
    scope = {"type": "http", "method": method, "path": path, "root_path": "",
             "headers": [(b"authorization", f"Bearer {TOKEN}".encode()), (b"content-length", b"2")]}

    async def receive():
        return {"type": "http.request", "body": b"{}", "more_body": False}

    async def send(message):
        sent.append(message)

    anyio.run(gate, scope, receive, send)
    return next(m["status"] for m in sent if m["type"] == "http.response.start")


def test_checkpoint_puts_take_upload_slots(tmp_path):
    async def app(scope, receive, send):
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b""})

    settings = ApiSettings(db=tmp_path / "r.db", api_token=TOKEN, api_max_uploads=1)
    gate = RequestGate(app, settings, frozenset({("POST", "/policies")}))
    assert through_gate(gate, "PUT", "/runs/r1/checkpoint") == 200  # a slot is free
    gate.uploading = 1  # one upload under way: the only slot
    assert through_gate(gate, "PUT", "/runs/r1/checkpoint") == 503
    assert through_gate(gate, "POST", "/policies") == 503
    assert through_gate(gate, "POST", "/runs") == 200  # not a body of that size: no slot needed


def test_the_default_body_limit_lets_the_largest_checkpoint_through():
    assert ApiSettings().api_max_body_bytes >= MAX_CHECKPOINT_BYTES


def test_a_seq_beyond_the_registrys_range_is_422(assigned):  # noqa: F811
    client, run_id = assigned
    beyond = checkpoint(run_id, "l1", 1).replace(b'"seq":1,', f'"seq":{2**31},'.encode())  # the model refuses it
    answer = put(client, run_id, beyond)
    assert answer.status_code == 422, answer.text
    assert put(client, run_id, checkpoint(run_id, "l1", 2**31 - 1)).status_code == 200


def test_a_run_that_ended_between_put_and_read_is_409(assigned, monkeypatch):  # noqa: F811
    client, run_id = assigned
    monkeypatch.setattr(CheckpointStore, "put", lambda self, run_id, seq, body: False)  # an older one, it said
    monkeypatch.setattr(CheckpointStore, "get", lambda self, run_id: None)  # then the run ended: it is gone
    answer = put(client, run_id, checkpoint(run_id, "l1", 1))
    assert answer.status_code == 409 and "has ended" in answer.json()["detail"], answer.text
