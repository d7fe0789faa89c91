"""`tendril learner`: takes training jobs over Zenoh, runs them, reports, saves the policies.

A job arrives as a query on the learner's own ``tendril/learner/<learner>/jobs``,
where the gateway sends the runs it assigned to it, or on the shared
``tendril/learner/jobs`` (a single learner); the reply acknowledges it, so the
sender knows a learner has it. A job that names another learner as its
assignee is refused on the own key and ignored, unanswered and unlogged, on the
shared one (every learner hears that query). The learner holds the liveliness
token ``tendril/learner/<learner>`` while it serves: the gateway's view of who
is alive. Progress and the outcome are put on
``tendril/learner/<learner>/runs/<run>/status`` (which access control lets
only this learner put on: the gateway believes that one) and, for anyone
watching, on ``tendril/learner/runs/<run>/status``; a put on
``tendril/learner/runs/<run>/cancel`` stops the run. The acknowledgement and
every status name this learner, so the gateway takes a run's reports only from
the learner that took it. A job names a built-in
scenario or carries a whole one: the learner never opens a path it is sent.
The policy is written to the learner's runs folder and, when a gateway is
configured, uploaded to it (retried; the gateway deduplicates by checksum).
Runs survive a learner restart: an unfinished job is resumed from its
checkpoint when the learner starts again, unless the gateway has given it to
another learner meanwhile. With a gateway, the checkpoint is also left there
(failover.py), so that another learner can take the run over.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path

import numpy as np

from tendril.errors import InputError
from tendril.files import write_json
from tendril.gateway_client import GatewayClient, GatewayError
from tendril.policy_file import PolicyFile
from tendril.wire import (
    LEARNER_JOBS_KEY,
    MAX_STATUS_ERROR_CHARS,
    JobAccepted,
    RunStatus,
    TrainJob,
    learner_alive_key,
    learner_jobs_key,
    learner_token_key,
    learner_status_key,
    parse_train_job,
    run_cancel_key,
    run_status_key,
)

from .failover import PUSH_EVERY_S, CheckpointPusher, adopt, fetch
from .remote import Cancelled
from .train import job_config, job_scenario, train_job

log = logging.getLogger("tendril.learner")
STATUS_EVERY_S = 0.5
ENDED = ("succeeded", "failed", "cancelled")  # a run the gateway has so is never resumed
# A run's last status is one Zenoh put, lost if the gateway is restarting or its registry is busy: it is
# said again after each of these pauses until GET /runs/{id} shows the run ended (about 2 minutes in all).
END_CONFIRM_PAUSES_S = (0.2, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0, 30.0, 60.0)
CLOSE_WAIT_S = 30.0  # close() waits this long in all for the runs to leave their checkpoints


class PolicyUploader:
    """POST /policies with the upload token, retried with back-off until the gateway acknowledges
    (tendril.gateway_client: connection errors and 5xx are retried, a 4xx is not)."""

    def __init__(self, api_url: str | None, token: str | None, attempts: int = 30):
        self.api_url = api_url
        self.gateway = GatewayClient(api_url, token, timeout_s=10, attempts=attempts) if api_url else None

    def upload(self, policy: PolicyFile) -> int | None:
        return None if self.gateway is None else self.gateway.upload_policy(policy)

    def run_status(self, run_id: str) -> str | None:
        """What the gateway says of a run (GET /runs/{id}), or None when it cannot say (no gateway, refused, down)."""
        found = self.run_owner(run_id)
        return None if found is None else found[0]

    def run_owner(self, run_id: str) -> tuple[str, str | None] | None:
        """The run's status and assigned learner as the gateway has them, or None when it cannot say."""
        if self.gateway is None:
            return None
        try:
            run = self.gateway.get_json(f"/runs/{run_id}", attempts=2)
            return str(run["status"]), None if run.get("learner") is None else str(run["learner"])
        except (GatewayError, KeyError, TypeError, ValueError, AttributeError) as exc:
            log.info("could not ask the gateway about run %s: %s", run_id, exc)
            return None

    def close(self) -> None:
        if self.gateway is not None:
            self.gateway.close()


class LearnerService:
    def __init__(self, session, runs_dir: Path, uploader: PolicyUploader, learner_id: str,
                 checkpoint_push_s: float = PUSH_EVERY_S):
        self.session, self.runs_dir, self.uploader, self.learner_id = session, runs_dir, uploader, learner_id
        self.checkpoint_push_s = checkpoint_push_s
        self._runs: dict[str, object] = {}
        self._lock = threading.Lock()
        self._closing = False
        self._threads: list[threading.Thread] = []
        self._jobs = self._own_jobs = self._cancels = self._alive = self._token = None
        self._stopping = threading.Event()  # set by close(): runs stop confirming their ends
        try:  # a declaration that fails leaves none of the others behind
            self._resume_unfinished()  # before taking jobs, so a resumed run cannot be started twice
            self._jobs = session.declare_queryable(LEARNER_JOBS_KEY, lambda query: self._on_job(query, own=False))
            self._own_jobs = session.declare_queryable(learner_jobs_key(learner_id),
                                                       lambda query: self._on_job(query, own=True))
            self._cancels = session.declare_subscriber(run_cancel_key("*"), self._on_cancel)
            self._alive = session.declare_queryable(
                learner_alive_key(learner_id),
                lambda query: query.reply(learner_alive_key(learner_id), json.dumps({"learner": learner_id,
                                                                                   "runs": len(self._runs)})))
            # last: a gateway that sees the token may send jobs at once
            self._token = session.liveliness().declare_token(learner_token_key(learner_id))
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop: runs under way keep their checkpoints and job files, and resume at the next start."""
        with self._lock:
            self._closing = True
            runs = list(self._runs.values())
        self._stopping.set()
        for run in runs:
            run.cancel()
        deadline = time.monotonic() + CLOSE_WAIT_S
        for thread in self._threads:
            thread.join(max(deadline - time.monotonic(), 0.0))  # each leaves its checkpoint on its way out
            if thread.is_alive():
                log.error("%s has not stopped within %g s; the gateway may give its run to another learner",
                          thread.name, CLOSE_WAIT_S)
        for declared in (self._token, self._jobs, self._own_jobs, self._cancels, self._alive):
            if declared is not None:  # the token first: now the gateway may hand the runs to another learner
                declared.undeclare()
        self.uploader.close()

    def _on_job(self, query, own: bool) -> None:
        try:
            job = parse_train_job(query.payload.to_bytes() if query.payload is not None else b"")
            if job.learner is not None and job.learner != self.learner_id:
                if not own:
                    return  # the shared key reaches every learner: the assignee answers, the others say nothing
                raise InputError(f"run {job.run_id} is assigned to learner {job.learner}, not to {self.learner_id}")
            job_scenario(job)
            self._start(job)  # a run already under way is acknowledged, not started again
        except InputError as exc:
            query.reply_err(json.dumps({"error": str(exc)}))
            return
        except Exception as exc:  # whatever failed, the sender must hear it, not time out
            log.error("could not start job: %s", exc)
            query.reply_err(json.dumps({"error": f"the learner could not start the run: {exc}"}))
            return
        query.reply(learner_jobs_key(self.learner_id) if own else LEARNER_JOBS_KEY,
                    JobAccepted(accepted=job.run_id, learner=self.learner_id).to_json())

    def _on_cancel(self, sample) -> None:
        run_id = str(sample.key_expr).split("/")[-2]
        with self._lock:
            run = self._runs.get(run_id)
        if run is not None:
            log.info("run %s cancelled", run_id)
            run.cancel()

    def _start(self, job: TrainJob) -> None:
        with self._lock:  # check and claim in one step: one thread per run, however often it is sent
            if job.run_id in self._runs:
                return
            self._runs[job.run_id] = _Placeholder()
        write_json(self.runs_dir / job.run_id / "job.json", json.loads(job.model_dump_json()))
        thread = threading.Thread(target=self._run, args=(job,), name=f"job-{job.run_id}", daemon=True)
        self._threads = [t for t in self._threads if t.is_alive()] + [thread]  # finished runs leave no trace
        thread.start()

    def _run(self, job: TrainJob) -> None:
        publishers: list = []  # declared inside the try: if that fails, the run fails and leaves _runs
        last_word: list[bytes] = []  # the run's final status, said again until the gateway has it
        last = [0.0]
        done_so_far = [0]
        started: list = []  # the run's RemoteRun once train_job has made it: its mean theta goes in each status
        pushers: list[CheckpointPusher] = []  # with a gateway: the run's checkpoint goes there too
        after_seq = [0]  # the seq of the gateway's checkpoint this run went on from
        lost = threading.Event()  # the gateway gave the run to another learner

        def status(state: str, iteration: int, total: int, **extra) -> None:
            message = RunStatus(run_id=job.run_id, learner=self.learner_id, status=state, iteration=iteration,
                                total=total, **extra).to_json()
            for publisher in publishers:  # the gateway's key, then the one for everyone watching
                publisher.put(message)
            if state in ENDED:
                last_word.append(message)

        def progress(done: int, total: int) -> None:
            done_so_far[0] = done
            if time.monotonic() - last[0] >= STATUS_EVERY_S or done == total:
                last[0] = time.monotonic()
                status("running", done, total, theta=started[0].mean_theta() if started else None)

        def keep(run) -> None:
            started.append(run)
            with self._lock:
                placeholder = self._runs.get(job.run_id)
                self._runs[job.run_id] = run
            if isinstance(placeholder, _Placeholder) and placeholder.cancelled:
                run.cancel()
            if self.uploader.gateway is not None:
                pushers.append(CheckpointPusher(self.uploader.gateway, run, self.learner_id, after_seq[0],
                                                self.checkpoint_push_s, on_lost=lambda: (lost.set(), run.cancel())))

        total = job.iterations * job.executions
        keep_job = False
        try:
            publishers.extend(self.session.declare_publisher(key) for key in
                              (learner_status_key(self.learner_id, job.run_id), run_status_key(job.run_id)))
            after_seq[0] = self._take_over(job)
            policy = train_job(self.session, job, runs_dir=self.runs_dir, progress=progress, on_run=keep)
            for pusher in pushers:  # the run is done: the gateway drops its checkpoint when it hears so
                pusher.stop(final=False)
            write_json(self.runs_dir / job.run_id / "policy.json", json.loads(policy.model_dump_json()))
            policy_id = self.uploader.upload(policy)
            status("succeeded", total, total, policy_id=policy_id, theta=tuple(policy.theta))
            log.info("run %s finished: theta %s, policy %s", job.run_id, np.round(policy.theta, 3).tolist(),
                        policy_id)
        except Cancelled:
            if lost.is_set():  # another learner goes on with it; this one says nothing more of it
                log.info("run %s stopped here: the gateway has given it to another learner", job.run_id)
            elif self._closing:  # the learner stops, not the run: it resumes at the next start
                log.info("run %s paused; it resumes when the learner starts again", job.run_id)
                keep_job = True
                for pusher in pushers:  # where it stands, for whichever learner goes on with it
                    pusher.stop(final=True)
                status("interrupted", min(done_so_far[0], total), total)
            else:
                status("cancelled", 0, total)
        except Exception as exc:  # reported to whoever started the run, and logged
            log.error("run %s failed: %s", job.run_id, exc)
            status("failed", 0, total, error=str(exc)[:MAX_STATUS_ERROR_CHARS])
        finally:
            for pusher in pushers:
                pusher.stop(final=False)
            if last_word and not self._confirm_end(job.run_id, last_word[-1], publishers[:1]):
                keep_job = True  # unconfirmed: at the next start the gateway is asked again (and the run resumed)
            for publisher in publishers:
                publisher.undeclare()
            with self._lock:
                self._runs.pop(job.run_id, None)
            if not keep_job:
                (self.runs_dir / job.run_id / "job.json").unlink(missing_ok=True)

    def _confirm_end(self, run_id: str, message: bytes, publishers: list) -> bool:
        """Say the run's last status again until the gateway shows the run ended, or no longer this learner's
        (True then, and without a gateway); False when it still does not after END_CONFIRM_PAUSES_S."""
        if self.uploader.gateway is None:
            return True
        for pause in END_CONFIRM_PAUSES_S:
            if self._stopping.wait(pause):
                return False  # the learner stops: the next start asks again
            owner = self.uploader.run_owner(run_id)
            if owner is not None and (owner[0] in ENDED or owner[1] != self.learner_id):
                return True
            for publisher in publishers:  # the gateway's own key: the one that counts
                publisher.put(message)
        log.warning("run %s: the gateway does not show it ended; asking again at the next start", run_id)
        return False

    def _take_over(self, job: TrainJob) -> int:
        """Adopt the gateway's checkpoint of the run when it is ahead of this learner's run directory (a run
        taken over from a learner that is gone); the seq to push above. InputError for a bad checkpoint."""
        if self.uploader.gateway is None:
            return 0
        try:
            checkpoint = fetch(self.uploader.gateway, job.run_id)  # retried; None only for a 404
        except GatewayError as exc:
            if (self.runs_dir / job.run_id / "incarnation.json").exists():  # this learner ran it: its ids move on
                log.warning("run %s: no checkpoint from the gateway (%s); going on from this learner's own",
                            job.run_id, exc)
                return 0
            # from scratch, its command ids would be the dead learner's, answered from the robots' reply caches
            raise GatewayError(f"cannot take run {job.run_id} over: the gateway's checkpoint could not be read "
                               f"({exc.reason})", method=exc.method, path=exc.path, status=exc.status) from None
        if checkpoint is None:
            return 0
        adopt(self.runs_dir / job.run_id, job_config(job), checkpoint)
        return checkpoint.seq

    def _resume_unfinished(self) -> None:
        for path in sorted(self.runs_dir.glob("*/job.json")):
            try:
                job = TrainJob.model_validate_json(path.read_text())
            except ValueError:
                log.error("ignoring unreadable job file %s", path)
                continue
            owner = self.uploader.run_owner(job.run_id)
            if owner is not None and owner[0] in ENDED:  # cancelled or finished while this learner was down
                log.info("not resuming run %s: the gateway has it %s", job.run_id, owner[0])
                path.unlink(missing_ok=True)
                continue
            if owner is not None and owner[1] != self.learner_id:  # it went on elsewhere, or waits to be placed
                log.info("not resuming run %s: the gateway has it with %s", job.run_id,
                         f"learner {owner[1]}" if owner[1] else "no learner")
                path.unlink(missing_ok=True)  # the run directory stays: if the run comes back, it goes on from it
                continue
            log.info("resuming run %s after a restart", job.run_id)
            self._start(job)


class _Placeholder:
    """Stands for a run between its acceptance and its RemoteRun; remembers an early cancel."""

    cancelled = False

    def cancel(self) -> None:
        self.cancelled = True
