"""A training run: many executions spread over the robots at hand, checkpointed as they go.

Each robot has a worker thread that takes the next unfinished execution, so K
robots keep K commands in flight and a slow link's latency overlaps. The run
directory holds everything needed to resume after SIGKILL:

    <dir>/config.json        what the run is (checked again on resume)
    <dir>/incarnation.json   bumped at every start: fresh command ids
    <dir>/done-<k>.json      execution k, finished (written once)
    <dir>/live.json          the executions under way (rewritten about every second)

All writes are atomic (write, then rename), so a kill leaves old or new files, never half.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from tendril.core.qac import QAC, Progress
from tendril.core.scenario import Scenario
from tendril.errors import InputError
from tendril.files import write_json
from tendril.link import LinkSettings

from .record import ExecutionRecord
from .remote import Cancelled, ExecutionSpec, RemoteExecution

log = logging.getLogger("tendril.learner")


class RunConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    run_id: str = Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.-]+$")
    scenario: Scenario
    seed: int
    iterations: int = Field(ge=1)
    starts: list[int] = Field(min_length=1, description="start state of execution k")
    theta0: tuple[float, float, float] | tuple[float, float, float, float] | None = None  # one per feature
    warm_start_from: str | None = None
    patience: int | None = Field(None, ge=1, description="stop an execution once its policy is still this long")
    tolerance: float = Field(1e-3, gt=0.0)


class RemoteRun:
    def __init__(self, session, config: RunConfig, robots: list[str], run_dir: Path, link: LinkSettings,
                 progress: Progress | None = None, checkpoint_s: float = 1.0):
        self.session, self.config, self.robots, self.dir, self.link = session, config, robots, run_dir, link
        self.progress, self.checkpoint_s = progress, checkpoint_s
        self.stop = threading.Event()
        self._lock = threading.Lock()
        self._live: dict[int, RemoteExecution] = {}
        self._done: dict[int, ExecutionRecord] = {}
        self._write_lock = threading.Lock()
        self._errors: list[BaseException] = []
        self._prepare()

    @property
    def total_iterations(self) -> int:
        return self.config.iterations * len(self.config.starts)

    def completed_iterations(self) -> int:
        with self._lock:
            live = sum(e.agent.iteration for e in self._live.values() if e.agent is not None)
            return live + self.config.iterations * len(self._done)

    def mean_theta(self) -> tuple[float, ...] | None:
        """The mean theta of the executions started so far (finished ones at their end), for status reports;
        None before any has started, or if it is not finite (a status may carry finite numbers only)."""
        with self._lock:
            thetas = [e.agent.theta for e in self._live.values() if e.agent is not None]
            thetas += [r.final.theta for r in self._done.values()]
        mean = np.mean(thetas, axis=0) if thetas else None
        return tuple(float(v) for v in mean) if mean is not None and np.isfinite(mean).all() else None

    def run(self) -> list[ExecutionRecord]:
        """Run every execution to its end; the finished executions, in index order."""
        todo: queue.Queue[int] = queue.Queue()
        saved_live = self._read_live()
        for k in range(len(self.config.starts)):
            if k not in self._done:
                todo.put(k)
        writer = threading.Thread(target=self._checkpoint_loop, name="learner-checkpoint", daemon=True)
        writer.start()
        workers = [threading.Thread(target=self._work, args=(robot, todo, saved_live), name=f"learner-{robot}",
                                    daemon=True) for robot in self.robots]
        for w in workers:
            w.start()
        for w in workers:
            while w.is_alive():
                w.join(0.2)
                if self._errors:
                    self.stop.set()
        finished = not self.stop.is_set()
        self.stop.set()
        writer.join()
        self._write_live()  # the last progress of a cancelled or failed run, for its resume
        if self._errors:
            raise self._errors[0]
        if not finished:
            raise Cancelled(self.config.run_id)
        return [self._done[k] for k in range(len(self.config.starts))]

    def cancel(self) -> None:
        self.stop.set()

    def checkpoint_state(self) -> tuple[int, list[ExecutionRecord], list[ExecutionRecord]]:
        """What live.json and the done files hold, for a checkpoint elsewhere (the gateway's): the
        incarnation, the finished executions and the latest consistent snapshots of those under way."""
        with self._lock:
            done = [self._done[k] for k in sorted(self._done)]
            live = {k: r for k, r in self._resumed_live.items() if k not in self._done}  # not started again yet
            live.update({k: e.snapshot for k, e in self._live.items() if e.snapshot is not None})
        return self.incarnation, done, [live[k] for k in sorted(live)]

    def _work(self, robot: str, todo: queue.Queue[int], saved_live: dict[int, ExecutionRecord]) -> None:
        while not self.stop.is_set():
            try:
                k = todo.get_nowait()
            except queue.Empty:
                return
            spec = ExecutionSpec(k, self.config.starts[k])
            execution = None
            try:
                execution = RemoteExecution(
                    self.session, robot, self.config.scenario, self.config.seed, spec, self.config.run_id,
                    self.incarnation, self.link, self.config.iterations, self.config.theta0, saved_live.get(k),
                    self.stop, convergence=self.config.patience and (self.config.patience, self.config.tolerance))
                execution.snapshot = saved_live.get(k)  # before it is live: no checkpoint may leave it out
                with self._lock:
                    self._live[k] = execution
                agent = execution.run(on_step=self._on_step)
                self._finish(k, execution, agent)
            except Cancelled:
                return
            except BaseException as exc:  # surfaced by run(); the checkpoint keeps the progress
                log.error("execution %d on %s failed: %s", k, robot, exc)
                self._errors.append(exc)
                return
            finally:
                if execution is not None:
                    execution.close()

    def _on_step(self, execution: RemoteExecution) -> None:
        # Snapshots are taken here, by the thread that owns the agent, so none is half-updated.
        now = time.monotonic()
        if now - execution.snapshot_at >= self.checkpoint_s:
            execution.snapshot, execution.snapshot_at = execution.record(), now
        if self.progress is not None:
            self.progress(self.completed_iterations(), self.total_iterations)

    def _checkpoint_loop(self) -> None:
        while not self.stop.wait(self.checkpoint_s):
            self._write_live()

    def _finish(self, k: int, execution: RemoteExecution, agent: QAC) -> None:
        record = execution.record()
        write_json(self.dir / f"done-{k}.json", record.to_dict())
        with self._lock:
            self._done[k] = record
            del self._live[k]
        if self.progress is not None:
            self.progress(self.completed_iterations(), self.total_iterations)

    def _write_live(self) -> None:
        with self._lock:
            records = {str(k): e.snapshot.to_dict() for k, e in self._live.items() if e.snapshot is not None}
        with self._write_lock:
            write_json(self.dir / "live.json", records)

    def _read_live(self) -> dict[int, ExecutionRecord]:
        path = self.dir / "live.json"
        if not path.exists():
            return {}
        return {int(k): ExecutionRecord.from_dict(v) for k, v in json.loads(path.read_text()).items()
                if v.get("agent")}

    def _prepare(self) -> None:
        """Create the run directory, or check it belongs to this very run and load what is done."""
        self.dir.mkdir(parents=True, exist_ok=True)
        config_path = self.dir / "config.json"
        mine = json.loads(self.config.model_dump_json())
        if config_path.exists():
            theirs = json.loads(config_path.read_text())
            if theirs != mine:
                changed = sorted(k for k in mine if mine.get(k) != theirs.get(k))
                raise InputError(f"run {self.config.run_id!r} exists in {self.dir} with other settings "
                                 f"({', '.join(changed)}); use another --run or the same settings")
            log.info("resuming run %s from %s", self.config.run_id, self.dir)
        else:
            write_json(config_path, mine)
        incarnation_path = self.dir / "incarnation.json"
        previous = json.loads(incarnation_path.read_text())["incarnation"] if incarnation_path.exists() else -1
        self.incarnation = previous + 1
        write_json(incarnation_path, {"incarnation": self.incarnation})
        for path in self.dir.glob("done-*.json"):
            record = ExecutionRecord.from_dict(json.loads(path.read_text()))
            self._done[record.index] = record
        self._resumed_live = self._read_live()  # what a checkpoint holds of executions before they start again
