"""A run's checkpoint kept with the gateway, so that another learner can finish a run this one leaves.

While a run trains, ``CheckpointPusher`` puts its checkpoint (tendril.run_checkpoint: what the run
directory holds) on PUT /runs/{id}/checkpoint at start, every ``every_s`` and when the learner stops;
the gateway keeps the newest and only from the run's assignee. A learner that is handed a run
(``adopt``) fetches it first and writes it into its run directory when it is ahead of what that
directory holds, so the run resumes exactly as a local resume does: same records, same random
streams, hence the theta of an uninterrupted run, bit for bit. The incarnation goes above every one
the run has used, wherever, so no command id is reused on a robot (each (run, seq) is applied once).
"""

from __future__ import annotations

import json
import logging
import threading
from pathlib import Path

from tendril.errors import InputError
from tendril.files import write_json
from tendril.gateway_client import GatewayClient, GatewayError
from tendril.run_checkpoint import MAX_CHECKPOINT_BYTES, CheckpointExecution, RunCheckpoint, parse_checkpoint, progress

from .record import ExecutionRecord
from .run import RemoteRun, RunConfig

log = logging.getLogger("tendril.learner")
PUSH_EVERY_S = 5.0  # `tendril learner --checkpoint-push-s`: what a taker may have to do again, at most


def fetch(gateway: GatewayClient, run_id: str) -> RunCheckpoint | None:
    """The gateway's newest checkpoint of the run, or None (it has none). InputError if it is not one."""
    body = gateway.get_checkpoint(run_id, MAX_CHECKPOINT_BYTES)
    return None if body is None else parse_checkpoint(body)


def adopt(run_dir: Path, config: RunConfig, checkpoint: RunCheckpoint) -> bool:
    """Write the checkpoint into the run directory if it is further on than what is there (True then);
    the incarnation in any case. InputError when it is of another run's settings or its records are bad."""
    mine = json.loads(config.model_dump_json())
    if checkpoint.config != mine:
        changed = sorted(k for k in mine if mine.get(k) != checkpoint.config.get(k))
        raise InputError(f"the gateway's checkpoint of run {config.run_id} has other settings ({', '.join(changed)})")
    try:
        for execution in checkpoint.done + checkpoint.live:
            ExecutionRecord.from_dict(execution.model_dump())
    except (TypeError, KeyError, ValueError) as exc:
        raise InputError(f"the gateway's checkpoint of run {config.run_id} has a bad record: {exc}") from None
    ahead = progress(checkpoint.done + checkpoint.live, config.iterations) > local_progress(run_dir, config.iterations)
    if ahead:
        for execution in checkpoint.done:
            write_json(run_dir / f"done-{execution.index}.json", execution.model_dump())
        write_json(run_dir / "live.json", {str(e.index): e.model_dump() for e in checkpoint.live})
        log.info("run %s: resuming from the checkpoint learner %s left (seq %d)", config.run_id,
                 checkpoint.learner, checkpoint.seq)
    path = run_dir / "incarnation.json"
    here = json.loads(path.read_text())["incarnation"] if path.exists() else -1
    write_json(path, {"incarnation": max(here, checkpoint.incarnation)})  # RemoteRun starts one above
    return ahead


def local_progress(run_dir: Path, iterations: int) -> int:
    """Iterations the run directory stands for (0 when it has nothing readable)."""
    records: list[CheckpointExecution] = []
    try:
        records += [CheckpointExecution.model_validate_json(p.read_bytes()) for p in run_dir.glob("done-*.json")]
        live = json.loads((run_dir / "live.json").read_text()) if (run_dir / "live.json").exists() else {}
        records += [CheckpointExecution.model_validate(v) for k, v in live.items() if int(k) not in
                    {r.index for r in records}]
    except (OSError, ValueError) as exc:
        log.warning("run directory %s is not readable (%s): taking the gateway's checkpoint", run_dir, exc)
        return -1
    return progress(records, iterations)


def checkpoint_of(run: RemoteRun, learner: str, seq: int) -> RunCheckpoint:
    incarnation, done, live = run.checkpoint_state()

    def wire(record: ExecutionRecord) -> CheckpointExecution:
        return CheckpointExecution.model_validate(record.to_dict())

    return RunCheckpoint(run_id=run.config.run_id, learner=learner, seq=seq, incarnation=incarnation,
                         config=json.loads(run.config.model_dump_json()), done=[wire(r) for r in done],
                         live=[wire(r) for r in live])


class CheckpointPusher:
    """Puts one run's checkpoint on the gateway now, then every ``every_s`` until ``stop``. ``lost`` is
    set (and ``on_lost`` called) when the gateway says the run is no longer this learner's."""

    def __init__(self, gateway: GatewayClient, run: RemoteRun, learner: str, after_seq: int, every_s: float,
                 on_lost):
        self.gateway, self.run, self.learner, self.seq, self.every_s = gateway, run, learner, after_seq, every_s
        self.on_lost, self.lost = on_lost, False
        self._stop = threading.Event()
        self._warned = False
        self.push()  # at once: the run's new incarnation is known before its first command
        self._thread = threading.Thread(target=self._loop, name=f"push-{run.config.run_id}", daemon=True)
        self._thread.start()

    def push(self) -> None:
        """One checkpoint to the gateway; whatever goes wrong is logged (once) and the next push goes on."""
        if self.lost:
            return
        try:
            self._push()
        except Exception as exc:  # a bad history, an odd answer: the pusher and the run outlive it
            self._warn(f"{type(exc).__name__}: {exc}")

    def _push(self) -> None:
        self.seq += 1
        body = checkpoint_of(self.run, self.learner, self.seq).to_json()
        if len(body) > MAX_CHECKPOINT_BYTES:
            self._warn(f"its checkpoint is {len(body)} bytes, over the {MAX_CHECKPOINT_BYTES} the gateway keeps")
            return
        try:
            kept = self.gateway.put_checkpoint(self.run.config.run_id, self.learner, body, attempts=2)
        except GatewayError as exc:
            if exc.status == 409:  # assigned to another learner now: it goes on from there
                self.lost = True
                log.warning("run %s is no longer this learner's (%s): stopping it here", self.run.config.run_id,
                            exc.excerpt)
                self.on_lost()
            else:
                self._warn(str(exc))
            return
        if not isinstance(kept, dict) or isinstance(kept.get("seq"), bool) or not isinstance(kept.get("seq"), int):
            raise ValueError(f"the gateway's answer to a checkpoint is not one: {str(kept)[:200]}")
        self.seq = max(self.seq, kept["seq"])  # a newer one there: go on above it

    def stop(self, final: bool) -> None:
        """Stop pushing; ``final``: push the checkpoint as it stands first (the learner stops, the run does not)."""
        self._stop.set()
        self._thread.join(30)
        if final:
            self.push()

    def _loop(self) -> None:
        while not self._stop.wait(self.every_s):
            self.push()

    def _warn(self, problem: str) -> None:
        if not self._warned:  # once per run: a gateway that is down says so in its own way
            self._warned = True
            log.warning("run %s: the gateway does not keep its checkpoint (%s); only this learner can resume it",
                        self.run.config.run_id, problem)
