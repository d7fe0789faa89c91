"""One training run against running robot services, from its settings to its policy file."""

from __future__ import annotations

import logging
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tendril.core.qac import Progress, default_start
from tendril.core.scenario import Scenario
from tendril.errors import InputError
from tendril.files import load_builtin_scenario
from tendril.link import LinkSettings
from tendril.policy_file import PolicyFile, Provenance, build_policy_file, utc_now
from tendril.robot_client import robot_links, serving_robots
from tendril.wire import TrainJob

from .record import ExecutionRecord
from .run import RemoteRun, RunConfig

log = logging.getLogger("tendril.learner")
DEFAULT_RUNS_DIR = Path(".tendril") / "runs"


def new_run_id() -> str:
    return f"run-{uuid.uuid4().hex[:12]}"


def run_config(scenario: Scenario, *, iterations: int, seed: int, executions: int = 1, run_id: str | None = None,
               starts: list[int] | None = None, theta0=None, warm_start_from: str | None = None,
               patience: int | None = None) -> RunConfig:
    """The learner's config of a run: what it is, checked again when it resumes (run.py). Start states are
    seeded ones unless given, the run id a new one; InputError when they do not fit the scenario."""
    if executions < 1:
        raise InputError("--executions must be at least 1")
    n_states = scenario.lattice().n_states
    starts = starts or [default_start(seed, k, n_states) for k in range(executions)]
    if len(starts) != executions or not all(0 <= s < n_states for s in starts):
        raise InputError(f"need {executions} start states within 0..{n_states - 1}, got {starts}")
    features = scenario.learning.features
    if theta0 is not None and len(theta0) != len(features):  # a warm start from a policy of other features
        raise InputError(f"theta0 has {len(theta0)} components; scenario {scenario.name!r} learns "
                         f"{len(features)} features ({', '.join(features)})")
    return RunConfig(run_id=run_id or new_run_id(), scenario=scenario, seed=seed, iterations=iterations, starts=starts,
                     theta0=None if theta0 is None else tuple(map(float, theta0)), warm_start_from=warm_start_from,
                     patience=patience)


def job_scenario(job: TrainJob) -> Scenario:
    """The scenario a job trains on: the one it carries, or a built-in by name (never a file)."""
    return job.scenario if isinstance(job.scenario, Scenario) else load_builtin_scenario(job.scenario)


def job_config(job: TrainJob) -> RunConfig:
    """The RunConfig of a job, the one way a TrainJob becomes a learner's run. Its robots and link profile
    are not part of it: they say where the run goes, not what it computes (train_job uses them)."""
    return run_config(job_scenario(job), iterations=job.iterations, seed=job.seed, executions=job.executions,
                      run_id=job.run_id, theta0=job.theta0, warm_start_from=job.warm_start_from)


def train(session, scenario: Scenario, robots: list[str], *, iterations: int, seed: int, executions: int = 1,
          run_id: str | None = None, starts: list[int] | None = None, runs_dir: Path = DEFAULT_RUNS_DIR,
          theta0=None, warm_start_from: str | None = None, checkpoint_s: float = 1.0,
          progress: Progress | None = None,
          on_run: Callable[[RemoteRun], None] | None = None) -> PolicyFile:
    config = run_config(scenario, iterations=iterations, seed=seed, executions=executions, run_id=run_id,
                        starts=starts, theta0=theta0, warm_start_from=warm_start_from)
    return train_config(session, config, robots, runs_dir=runs_dir, checkpoint_s=checkpoint_s, progress=progress,
                        on_run=on_run)


def train_job(session, job: TrainJob, *, runs_dir: Path = DEFAULT_RUNS_DIR,
              progress: Progress | None = None,
              on_run: Callable[[RemoteRun], None] | None = None) -> PolicyFile:
    """A job's run: its config (job_config) on its robots. A learner changes no link (access control
    denies it): the gateway sets a job's link profile on its robots before handing the job out, and
    the run fails unless every robot reports that profile."""
    return train_config(session, job_config(job), job.robots, expected_link_profile=job.link_profile,
                        runs_dir=runs_dir, progress=progress, on_run=on_run)


def train_config(session, config: RunConfig, robots: list[str], *, expected_link_profile: str | None = None,
                 runs_dir: Path = DEFAULT_RUNS_DIR, checkpoint_s: float = 1.0,
                 progress: Progress | None = None,
                 on_run: Callable[[RemoteRun], None] | None = None) -> PolicyFile:
    """Run ``config`` on ``robots`` (none: every robot serving its scenario) to its policy file. The
    robots' links stay as they are; with an ``expected_link_profile``, InputError names the first robot
    whose info reports another before a step is taken. The provenance names the first robot's link."""
    robots = list(dict.fromkeys(robots)) or serving_robots(session, config.scenario)  # one worker per robot
    links = robot_links(session, robots, config.scenario)
    if expected_link_profile is not None:
        check_link_profile(links, expected_link_profile)
    link = links[robots[0]]
    started = utc_now()
    run = RemoteRun(session, config, robots, runs_dir / config.run_id, link, progress, checkpoint_s)
    if on_run is not None:
        on_run(run)
    records = run.run()
    return policy_from_records(config, records, link, started)


def check_link_profile(links: dict[str, LinkSettings], profile: str) -> None:
    """InputError unless every robot's link (robot_links) is the run's profile."""
    for robot, link in links.items():
        if link.profile != profile:
            raise InputError(f"robot {robot!r} has link {link.profile!r}, the run asks for {profile!r}; "
                             "the gateway sets it when it hands the run out")


def policy_from_records(config: RunConfig, records: list[ExecutionRecord], link: LinkSettings,
                        started) -> PolicyFile:
    agents = [r.final for r in records]
    thetas = np.array([a.theta for a in agents])
    ws = np.array([a.w for a in agents])
    memories = [a.feature_memory() for a in agents]
    history = np.mean([r.theta_history() for r in records], axis=0)
    learning = config.scenario.learning
    provenance = Provenance(
        run_id=config.run_id, seed=config.seed, alpha=learning.alpha, beta=learning.beta, gamma=learning.gamma,
        iterations=config.iterations, executions=len(records), robot=sorted({r.robot for r in records}),
        link_profile=link.profile, warm_start_from=config.warm_start_from, started_at=started, finished_at=utc_now(),
    )
    thumbnails: dict[str, str] = {}
    for record in records:
        for name, image in record.images.items():
            thumbnails.setdefault(name, image)
    return build_policy_file(config.scenario, thetas, ws, memories, config.starts, [a.state for a in agents],
                             history, provenance, thumbnails)
