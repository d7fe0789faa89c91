"""An acknowledged upload survives a SIGKILL of the gateway (restart it, and every 2xx policy is
there), and a power cut: the registry syncs its write-ahead log before each 201.

A SIGKILL alone cannot catch a missing fsync (the kernel still holds the written pages), so the
sync is checked where it happens: in SQLite's settings and in the gateway's system calls.
"""

import hashlib
import os
import re
import select
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
from tests.helpers.gateway import AUTH, free_port, gateway_process, train_policy

SYNCED_UPLOADS = 12
# "<pid> <unix time> fdatasync(<fd></path/of/the/file>) = 0", as strace -f -ttt -y writes it
SYNC_CALL = re.compile(r"^\d+\s+(\d+\.\d+) f(?:data)?sync\(\d+<([^>]*)>", re.MULTILINE)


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


def test_the_registry_logs_ahead_and_syncs_every_commit(client):
    """WAL with synchronous=FULL: each commit's log frames are fsynced before the commit returns.
    (NORMAL would sync only at checkpoints, and an acknowledged upload could vanish in a power cut.)"""
    db = client.app.state.registry.db
    assert db.read("PRAGMA journal_mode") == [("wal",)]
    assert db.read("PRAGMA synchronous") == [(2,)]  # 0 OFF, 1 NORMAL, 2 FULL, 3 EXTRA


@contextmanager
def syscall_trace(pid: int, out: Path) -> Iterator[None]:
    """strace following every thread of process pid, writing its fsync and fdatasync calls to out."""
    tracer = subprocess.Popen(["strace", "-f", "-ttt", "-y", "-e", "trace=fsync,fdatasync", "-o", str(out),
                               "-p", str(pid)], stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([tracer.stderr], [], [], 10)
        said = tracer.stderr.readline() if ready else ""
        if "attached" not in said:  # e.g. ptrace is not allowed in this container
            unavailable(f"strace cannot trace the gateway: {said.strip() or 'no answer in 10 s'}")
        yield
    finally:
        tracer.send_signal(signal.SIGINT)  # detaches, having written every call it saw
        tracer.wait(timeout=30)
        tracer.stderr.close()


def unavailable(reason: str) -> None:
    """Skip here; fail in CI, which installs strace (scripts/setup.sh --tests) and so requires it."""
    (pytest.fail if os.environ.get("CI") else pytest.skip)(reason)


def test_each_upload_syncs_the_log_before_its_201(tmp_path):
    if shutil.which("strace") is None:
        unavailable("needs strace (Debian package strace) to see the gateway's fsync calls")
    base = train_policy()
    db, port, trace = tmp_path / "registry.db", free_port(), tmp_path / "sync.trace"
    handled: list[tuple[float, float]] = []  # when each upload was sent, and when its 201 came
    with gateway_process(db, port) as server, syscall_trace(server.pid, trace), httpx.Client(timeout=30) as http:
        for i in range(SYNCED_UPLOADS):
            sent = time.time()  # the clock strace -ttt stamps calls with
            reply = http.post(f"http://127.0.0.1:{port}/policies", content=distinct_policy(base, i),
                              headers={**AUTH, "Content-Type": "application/json"})
            handled.append((sent, time.time()))
            assert reply.status_code == 201, reply.text
    syncs = [float(at) for at, path in SYNC_CALL.findall(trace.read_text()) if path.endswith(f"{db.name}-wal")]
    unsynced = [i for i, (sent, replied) in enumerate(handled) if not any(sent <= at <= replied for at in syncs)]
    assert not unsynced, (f"uploads {unsynced} of {SYNCED_UPLOADS} got their 201 without an fsync of the WAL "
                          f"while they were handled ({len(syncs)} WAL syncs in all)")
