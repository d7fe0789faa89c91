"""Running an experiment through the real pipeline: router, robot service and learner as processes.

Unless ``connect`` names a running router, the router and a robot service
with one robot per parallel lane are started here, as separate processes, and
stopped at the end. The learner runs in this process.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tendril.core.features import FeatureMemory
from tendril.core.qac import Progress
from tendril.core.scenario import Scenario
from tendril.processes import ProcessGroup, free_port, start_router, start_sim
from tendril.zenoh_config import open_session

if TYPE_CHECKING:  # the learner is imported when a run starts, as in run_remote
    from tendril.learner.record import ExecutionRecord


@contextlib.contextmanager
def pipeline_session(scenario_ref: str, robots: list[str], connect: str | None = None,
                     link_args: tuple[str, ...] = (), log_dir: Path | None = None,
                     zenoh_config: Path | None = None) -> Iterator:
    """A learner's Zenoh session with ``robots`` being served, started here unless ``connect``.

    ``zenoh_config`` (a Zenoh JSON5 file, docs/security.md) applies to a running router's plane only.
    """
    with contextlib.ExitStack() as stack:
        if connect is None:
            group = stack.enter_context(ProcessGroup(log_dir))
            connect = f"tcp/127.0.0.1:{free_port()}"
            start_router(group, connect)
            start_sim(group, connect, robots, scenario_ref, link_args)
        else:
            group = None
        session = open_session("client", connect=[connect], connect_timeout_s=10.0,
                               config_file=None if group else zenoh_config)
        stack.callback(session.close)
        yield session


def run_remote(session, scenario: Scenario, robots: list[str], starts: list[int], seed: int, iterations: int,
               run_id: str, runs_dir: Path | None = None, theta0=None, patience: int | None = None,
               progress: Progress | None = None) -> list[ExecutionRecord]:
    """Executions ``k`` (start ``starts[k]``, stream (seed, k)) over the robots; their final records."""
    from tendril.learner.run import RemoteRun
    from tendril.learner.train import run_config
    from tendril.robot_client import check_robots

    link = check_robots(session, robots, scenario)
    config = run_config(scenario, iterations=iterations, seed=seed, executions=len(starts), run_id=run_id,
                        starts=starts, theta0=theta0, patience=patience)
    with contextlib.ExitStack() as stack:
        if runs_dir is None:
            runs_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="tendril-")))
        return RemoteRun(session, config, robots, runs_dir / run_id, link, progress).run()


def records_theta(records: list[ExecutionRecord]) -> tuple[np.ndarray, np.ndarray]:
    """Final thetas (N, 3) and theta histories (T + 1, N, 3)."""
    final = np.array([r.final.theta for r in records])
    history = np.stack([r.theta_history() for r in records], axis=1)
    return final, history


def records_memories(records: list[ExecutionRecord]) -> list[FeatureMemory]:
    return [r.final.feature_memory() for r in records]
