"""The gateway's RunDispatcher over Zenoh: runs go to a learner, its reports come back.

A run is handed over as a query on ``tendril/learner/jobs``: the learner's
reply is the acknowledgement, so a run no learner takes fails at once with a
message saying so, instead of waiting forever. Reports arrive on
``tendril/learner/runs/<run>/status`` and go into the RunStore.
"""

from __future__ import annotations

import json
import logging
import time

from tendril.policy_file import PolicyFile
from tendril.wire import LEARNER_JOBS_KEY, RunStatus, TrainJob, run_cancel_key, run_status_key
from tendril.zenoh_config import open_session

from .schemas import RunRequest
from .storage import Registry

log = logging.getLogger("tendril.api")
PROGRESS_EVERY_S = 0.5  # each report is one fsynced write


class ZenohDispatcher:
    def __init__(self, registry: Registry, endpoint: str, job_timeout_s: float = 5.0):
        self.registry, self.job_timeout_s = registry, job_timeout_s
        self.session = open_session("client", connect=[endpoint], connect_timeout_s=10.0)
        self._last_report: dict[str, float] = {}
        self._status = self.session.declare_subscriber(run_status_key("*"), self._on_status)

    def submit(self, run: RunRequest, run_id: str) -> None:
        theta0 = None
        if run.warm_start is not None:
            stored = self.registry.policies.get(int(run.warm_start))
            theta0 = PolicyFile.model_validate_json(stored.body).theta
        job = TrainJob(run_id=run_id, scenario=run.scenario, robots=list(run.robots), iterations=run.iterations,
                       seed=run.seed, executions=run.executions, theta0=theta0,
                       warm_start_from=None if run.warm_start is None else str(run.warm_start))
        for reply in self.session.get(LEARNER_JOBS_KEY, payload=job.to_json(), timeout=self.job_timeout_s):
            if reply.ok is not None:
                return
            raise RuntimeError(json.loads(reply.err.payload.to_bytes()).get("error", "the learner refused the run"))
        raise RuntimeError(f"no learner answered on {LEARNER_JOBS_KEY}; is `tendril learner` running?")

    def cancel(self, run_id: str) -> None:
        self.session.put(run_cancel_key(run_id), b"")

    def close(self) -> None:
        self._status.undeclare()
        self.session.close()

    def _on_status(self, sample) -> None:
        try:
            status = RunStatus.model_validate_json(sample.payload.to_bytes())
        except ValueError:
            log.warning("ignoring an unreadable run status on %s", sample.key_expr)
            return
        runs = self.registry.runs
        try:
            if status.status == "running":
                now = time.monotonic()
                if now - self._last_report.get(status.run_id, 0.0) >= PROGRESS_EVERY_S and status.total > 0:
                    self._last_report[status.run_id] = now
                    runs.report_progress(status.run_id, min(status.iteration, status.total), status.total)
            elif status.status == "succeeded":
                runs.report_progress(status.run_id, status.total, max(status.total, 1))
                runs.finish(status.run_id, status.policy_id, None)
            elif status.status == "failed":
                runs.finish(status.run_id, None, status.error or "the learner failed")
            elif status.status == "cancelled":  # already so if the gateway asked; else the learner did
                runs.finish(status.run_id, None, "the learner cancelled the run")
        except LookupError:
            log.warning("a status for run %s, which this gateway does not know", status.run_id)
