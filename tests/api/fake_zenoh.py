"""A Zenoh session stand-in for the gateway's placement and status code: jobs are answered by a function,
tokens are a set, nothing goes over a network (a real router makes these tests slow and timing-bound)."""

from __future__ import annotations

from types import SimpleNamespace

from tendril.wire import JobAccepted, TrainJob, learner_token_key


class Declared:
    def __init__(self):
        self.undeclared = False

    def undeclare(self) -> None:
        self.undeclared = True


def payload(data: bytes) -> SimpleNamespace:
    return SimpleNamespace(to_bytes=lambda: data)


def sample(key: str, data: bytes) -> SimpleNamespace:
    return SimpleNamespace(key_expr=key, payload=payload(data))


def acknowledged(learner: str):
    """A job answer: ``learner`` takes every job sent to it."""
    def answer(key: str, job: TrainJob) -> list:
        return [SimpleNamespace(ok=SimpleNamespace(payload=payload(
            JobAccepted(accepted=job.run_id, learner=learner).to_json())), err=None)]
    return answer


class FakeSession:
    """``tokens``: learners alive; ``answer(key, job)``: the replies to a job query (or it raises)."""

    def __init__(self, tokens=(), answer=None, fail_subscriber: bool = False):
        self.tokens, self.answer, self.fail_subscriber = set(tokens), answer, fail_subscriber
        self.sent: list[tuple[str, TrainJob]] = []
        self.closed = False

    def liveliness(self) -> SimpleNamespace:
        replies = [SimpleNamespace(ok=SimpleNamespace(key_expr=learner_token_key(t))) for t in sorted(self.tokens)]
        return SimpleNamespace(declare_subscriber=lambda *a, **k: Declared(), get=lambda *a, **k: replies)

    def declare_subscriber(self, key, callback) -> Declared:
        if self.fail_subscriber:
            raise RuntimeError("the router refused the subscriber")
        return Declared()

    def get(self, key, payload=None, timeout=None) -> list:
        job = TrainJob.model_validate_json(payload)
        self.sent.append((key, job))
        return self.answer(key, job) if self.answer else []

    def put(self, key, data) -> None:
        pass

    def close(self) -> None:
        self.closed = True
