"""Stored rows turned into response bodies."""

from __future__ import annotations

from .schemas import PolicySummary, Progress, Run
from .storage import Labels, PolicyMeta, StoredPolicy, StoredRun


def summary(meta: PolicyMeta, labels: Labels) -> dict:
    return {"id": meta.id, "scenario": meta.scenario, "robot": meta.robot, "version": meta.version,
            "checksum": meta.checksum, "run_id": meta.run_id, "created_at": meta.created_at,
            "tags": labels.tags, "aliases": labels.aliases}


def detail_bytes(stored: StoredPolicy, labels: Labels) -> bytes:
    """A PolicyDetail body. The stored policy JSON is spliced in as it is: decoding and
    re-encoding it would cost far more than everything else in the request."""
    head = PolicySummary(**summary(stored.meta, labels)).model_dump_json()  # the same form as GET /policies
    return head[:-1].encode() + b',"policy":' + stored.body + b"}"


def download_filename(meta: PolicyMeta) -> str:
    robot = meta.robot.replace(",", "+")
    return f"{meta.scenario}-{robot}-v{meta.version}.json"


def run_view(run: StoredRun) -> Run:
    return Run(id=run.id, status=run.status, request=run.request,
               progress=Progress(iteration=run.iteration, total=run.total), policy_id=run.policy_id,
               error=run.error, created_at=run.created_at, started_at=run.started_at, finished_at=run.finished_at)
