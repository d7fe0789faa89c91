"""A learner whose gateway is unreliable: the run's last status is said again until the gateway shows the
run ended; a run taken over whose checkpoint cannot be read fails clearly instead of starting again with
the dead learner's command ids; the checkpoint pusher outlives what goes wrong in one push. Over stand-ins
for Zenoh and the gateway (a real router and gateway make these slow and timing-bound)."""

import threading
import time
from types import SimpleNamespace

import httpx
import pytest

from tendril.gateway_client import GatewayClient, GatewayUnavailable
from tendril.learner import service as service_module
from tendril.learner.failover import CheckpointPusher
from tendril.learner.service import LearnerService, PolicyUploader
from tendril.wire import RunStatus, TrainJob, learner_status_key

JOB = TrainJob(run_id="run-1", scenario="planar", robots=["clear-1"], iterations=10)


class Declared:
    def __init__(self, key: str = "", puts: list | None = None):
        self.key, self.puts = key, puts

    def put(self, message) -> None:
        self.puts.append((self.key, RunStatus.model_validate_json(message).status))

    def undeclare(self) -> None:
        pass


class Session:
    """Declares everything, keeps every status put, sends nothing anywhere."""

    def __init__(self):
        self.puts: list[tuple[str, str]] = []

    def declare_queryable(self, *args, **kwargs):
        return Declared()

    declare_subscriber = declare_queryable

    def liveliness(self):
        return SimpleNamespace(declare_token=lambda key: Declared())

    def declare_publisher(self, key: str):
        return Declared(key, self.puts)


class Uploader(PolicyUploader):
    """A gateway whose GET /runs/{id} says ``owners`` in turn (the last one from then on)."""

    def __init__(self, owners: list, checkpoint=None):
        super().__init__(None, None)
        self.owners, self.asked = list(owners), 0
        self.gateway = SimpleNamespace(get_checkpoint=checkpoint or (lambda run_id, max_bytes: None))

    def run_owner(self, run_id):
        self.asked += 1
        return self.owners.pop(0) if len(self.owners) > 1 else self.owners[0]


def run_failing(tmp_path, monkeypatch, uploader) -> Session:
    """The job run to its end on a learner whose training fails at once."""
    monkeypatch.setattr(service_module, "END_CONFIRM_PAUSES_S", (0.0,) * 4)
    monkeypatch.setattr(service_module, "train_job", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("no robot")))
    session = Session()
    learner = LearnerService(session, tmp_path, uploader, "me")
    (tmp_path / JOB.run_id).mkdir(exist_ok=True)
    (tmp_path / JOB.run_id / "job.json").write_text(JOB.model_dump_json())
    learner._run(JOB)
    return session


def own_key_puts(session: Session) -> list[str]:
    return [status for key, status in session.puts if key == learner_status_key("me", JOB.run_id)]


def test_the_last_status_is_said_again_until_the_gateway_shows_the_run_ended(tmp_path, monkeypatch):
    session = run_failing(tmp_path, monkeypatch, Uploader([("running", "me"), None, ("failed", "me")]))
    assert own_key_puts(session) == ["failed", "failed", "failed"]  # once, then after each "not yet"
    assert not (tmp_path / JOB.run_id / "job.json").exists()


def test_a_last_status_never_confirmed_keeps_the_job_for_the_next_start(tmp_path, monkeypatch):
    uploader = Uploader([("running", "me")])
    session = run_failing(tmp_path, monkeypatch, uploader)
    assert own_key_puts(session) == ["failed"] * 5 and uploader.asked == 4  # bounded
    assert (tmp_path / JOB.run_id / "job.json").exists()


def test_a_taker_that_cannot_read_the_checkpoint_fails_the_run_clearly(tmp_path, monkeypatch):
    def unavailable(run_id, max_bytes):
        raise GatewayUnavailable("GET failed: 503", method="GET", path="/runs/run-1/checkpoint", status=503)

    trained = []
    monkeypatch.setattr(service_module, "END_CONFIRM_PAUSES_S", (0.0,))
    monkeypatch.setattr(service_module, "train_job", lambda *a, **k: trained.append(1) or (_ for _ in ()).throw(
        RuntimeError("stop here")))
    errors = []
    monkeypatch.setattr(service_module.log, "error", lambda message, *args: errors.append(message % args))
    learner = LearnerService(Session(), tmp_path, Uploader([("failed", "me")], unavailable), "me")
    learner._run(JOB)
    assert trained == [] and "cannot take run run-1 over" in errors[0]  # no try from scratch, with old ids
    (tmp_path / JOB.run_id).mkdir(exist_ok=True)
    (tmp_path / JOB.run_id / "incarnation.json").write_text('{"incarnation": 3}')  # this learner's own run
    learner._run(JOB)
    assert trained == [1]  # it goes on from its own directory: its command ids move on from 3


def test_the_checkpoint_fetch_is_retried_on_5xx():
    answers = iter([httpx.Response(503), httpx.Response(502), httpx.Response(200, content=b"{}")])
    client = GatewayClient("http://gateway", transport=httpx.MockTransport(lambda request: next(answers)),
                           sleep=lambda s: None)
    assert client.get_checkpoint("run-1") == b"{}"


def test_the_checkpoint_pusher_outlives_a_bad_push(monkeypatch):
    answers = [["not", "a", "dict"], {"run_id": "run-1", "seq": 7, "stored": False}]
    pushed = threading.Event()

    def put_checkpoint(run_id, learner, body, attempts):
        answer = answers.pop(0) if answers else {"run_id": run_id, "seq": 0, "stored": True}
        if not answers:
            pushed.set()
        return answer

    states = iter([ValueError("theta is not finite")])

    def checkpoint_state():  # the first snapshot cannot be made into a checkpoint, the next ones can
        for error in states:
            raise error
        return 0, [], []

    run = SimpleNamespace(config=SimpleNamespace(run_id="run-1", model_dump_json=lambda: '{"run_id": "run-1"}'),
                          checkpoint_state=checkpoint_state)
    pusher = CheckpointPusher(SimpleNamespace(put_checkpoint=put_checkpoint), run, "me", 0, 0.01, lambda: None)
    assert pushed.wait(10)  # the pushes after the bad ones went on
    deadline = time.monotonic() + 10
    while pusher.seq < 8 and time.monotonic() < deadline:
        time.sleep(0.01)
    pusher.stop(final=False)
    assert pusher.seq >= 8  # it went on above the seq the gateway said it had
