"""An acknowledged upload survives a SIGKILL of the gateway: restart it, and every 2xx policy is there."""

import hashlib
import signal
import threading

import httpx
from api_helpers import AUTH, free_port, gateway_process, train_policy


def distinct_policy(base, i: int) -> str:
    """A real learner output, made distinct (its own checksum) by its run id."""
    provenance = base.provenance.model_copy(update={"run_id": f"run-{i}"})
    return base.model_copy(update={"provenance": provenance}).model_dump_json()


def test_every_acknowledged_policy_survives_sigkill(tmp_path):
    base = train_policy()
    db, port = tmp_path / "registry.db", free_port()
    acknowledged: dict[int, str] = {}
    enough = threading.Event()

    with gateway_process(db, port) as server:
        url = f"http://127.0.0.1:{port}/policies"
        headers = {**AUTH, "Content-Type": "application/json"}
        # the kill comes from another thread while uploads go on, so it lands mid-request
        killer = threading.Thread(target=lambda: enough.wait(30) and server.send_signal(signal.SIGKILL))
        killer.start()
        with httpx.Client(timeout=10.0) as http:
            for i in range(5000):
                try:
                    reply = http.post(url, content=distinct_policy(base, i), headers=headers)
                except httpx.TransportError:
                    break
                assert reply.status_code == 201, reply.text
                acknowledged[reply.json()["id"]] = reply.json()["checksum"]
                if len(acknowledged) == 30:
                    enough.set()
        killer.join()
        assert server.wait(timeout=10) == -signal.SIGKILL
    assert len(acknowledged) >= 30

    with gateway_process(db, port), httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10.0) as http:
        for policy_id, checksum in acknowledged.items():
            detail = http.get(f"/policies/{policy_id}").json()
            assert detail["checksum"] == checksum
            stored = http.get(f"/policies/{policy_id}/download").content
            assert "sha256:" + hashlib.sha256(stored).hexdigest() == checksum
        # a learner retrying an acknowledged upload finds it instead of making a duplicate
        retry = http.post("/policies", content=distinct_policy(base, 0), headers=headers)
        assert retry.status_code == 200 and retry.json()["checksum"] == acknowledged[1]
