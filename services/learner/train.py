"""One training run against running robot services, from its settings to its policy file."""

from __future__ import annotations

import logging
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tendril.core.features import FeatureMemory
from tendril.core.qac import default_start
from tendril.core.scenario import Scenario
from tendril.errors import InputError
from tendril.policy_file import PolicyFile, Provenance, build_policy_file, utc_now
from tendril.robot_client import check_robots, serving_robots
from tendril.wire import LinkSettings

from .run import RemoteRun, RunConfig

log = logging.getLogger("tendril.learner")
DEFAULT_RUNS_DIR = Path(".tendril") / "runs"


def new_run_id() -> str:
    return f"run-{uuid.uuid4().hex[:12]}"


def train(session, scenario: Scenario, robots: list[str], *, iterations: int, seed: int, executions: int = 1,
          run_id: str | None = None, starts: list[int] | None = None, runs_dir: Path = DEFAULT_RUNS_DIR,
          theta0=None, warm_start_from: str | None = None, checkpoint_s: float = 1.0,
          progress: Callable[[int, int], None] | None = None,
          on_run: Callable[[RemoteRun], None] | None = None) -> PolicyFile:
    if executions < 1:
        raise InputError("--executions must be at least 1")
    n_states = scenario.lattice().n_states
    starts = starts or [default_start(seed, k, n_states) for k in range(executions)]
    if len(starts) != executions or not all(0 <= s < n_states for s in starts):
        raise InputError(f"need {executions} start states within 0..{n_states - 1}, got {starts}")
    robots = list(dict.fromkeys(robots)) or serving_robots(session, scenario)  # one worker per robot
    link = check_robots(session, robots, scenario)
    run_id = run_id or new_run_id()
    config = RunConfig(run_id=run_id, scenario=scenario, seed=seed, iterations=iterations, starts=starts,
                       theta0=None if theta0 is None else tuple(map(float, theta0)), warm_start_from=warm_start_from)
    started = utc_now()
    run = RemoteRun(session, config, robots, runs_dir / run_id, link, progress, checkpoint_s)
    if on_run is not None:
        on_run(run)
    records = run.run()
    return policy_from_records(scenario, config, records, robots, link, started)


def policy_from_records(scenario: Scenario, config: RunConfig, records: list[dict], robots: list[str],
                        link: LinkSettings, started) -> PolicyFile:
    agents = [r["agent"] for r in records]
    thetas = np.array([a["theta"] for a in agents])
    ws = np.array([a["w"] for a in agents])
    memories = [FeatureMemory.from_dict(a["memory"]) for a in agents]
    history = np.mean([np.asarray(r["history"]) for r in records], axis=0)
    learning = scenario.learning
    provenance = Provenance(
        run_id=config.run_id, seed=config.seed, alpha=learning.alpha, beta=learning.beta, gamma=learning.gamma,
        iterations=config.iterations, executions=len(records), robot=sorted({r["robot"] for r in records}),
        link_profile=link.profile, warm_start_from=config.warm_start_from, started_at=started, finished_at=utc_now(),
    )
    thumbnails: dict[str, str] = {}
    for record in records:
        for name, image in record.get("images", {}).items():
            thumbnails.setdefault(name, image)
    return build_policy_file(scenario, thetas, ws, memories, config.starts, [a["state"] for a in agents],
                             history, provenance, thumbnails)
