"""Helpers of the API tests: real policies trained with tendril.core, and a real in-process learner."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from pathlib import Path

import httpx
import numpy as np
from tendril.api.schemas import RunRequest
from tendril.api.settings import ApiSettings
from tendril.api.storage import Registry

from tendril.core.feature_table import FeatureTableEnv
from tendril.core.features import FeatureMemory
from tendril.core.vectorized import train_vectorized
from tendril.files import load_feature_table, load_scenario
from tendril.policy_file import PolicyFile, Provenance, build_policy_file
from tendril.processes import free_port  # noqa: F401  (tests import it from here)

TOKEN = "s3cret-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
# The feature tables shipped with the scenarios, by scenario name: what an offline learner can train on.
FEATURE_TABLES = {"planar": "planar-paper.json"}


def feature_env(scenario_name: str) -> FeatureTableEnv:
    scenario = load_scenario(scenario_name)
    if scenario_name not in FEATURE_TABLES:
        raise LookupError(f"no feature table is shipped for scenario {scenario_name!r}")
    table = load_feature_table(resources.files("tendril.scenarios.features").joinpath(FEATURE_TABLES[scenario_name]))
    return FeatureTableEnv(scenario.lattice(), table, scenario.virtual_state_indices())


def split_memory(memory: FeatureMemory, n: int) -> list[FeatureMemory]:
    return [FeatureMemory(memory.seen[i], memory.i_avg[i], memory.s_obj[i], memory.blocked[i]) for i in range(n)]


def train_policy(seed: int = 0, starts: tuple[int, ...] = (0, 8), iterations: int = 300, run_id: str = "r1",
                 robots: tuple[str, ...] = ("tendril-1",), theta0=None, progress=None,
                 scenario_name: str = "planar") -> PolicyFile:
    """A policy file as a learner produces it: Algorithm 1 on a feature table, K executions in lock-step."""
    scenario = load_scenario(scenario_name)
    lattice = scenario.lattice()
    res = train_vectorized(lattice, feature_env(scenario_name), scenario.learning, seed, list(starts),
                           iterations=iterations, theta0=theta0, progress=progress)
    learning = scenario.learning
    provenance = Provenance(run_id=run_id, seed=seed, alpha=learning.alpha, beta=learning.beta, gamma=learning.gamma,
                            iterations=iterations, executions=len(starts), robot=list(robots))
    return build_policy_file(scenario, res.theta, res.w, split_memory(res.memory, len(starts)), list(starts),
                             res.states.tolist(), res.theta_history.mean(axis=1), provenance)


class Cancelled(Exception):
    pass


class TrainingDispatcher:
    """A learner in threads: trains each run for real and reports as the Zenoh learner will."""

    def __init__(self, registry: Registry, report_every: int = 25, max_work: int = 2_000_000):
        # max_work bounds iterations x executions: theta's history alone takes 24 bytes per unit
        self.registry, self.report_every, self.max_work = registry, report_every, max_work
        self.stops: dict[str, threading.Event] = {}
        self.threads: dict[str, threading.Thread] = {}
        self.gate = threading.Event()  # tests may hold a run at its first report
        self.gate.set()

    def submit(self, run: RunRequest, run_id: str) -> None:
        if run.iterations * run.executions > self.max_work:
            raise ValueError(f"this learner trains at most {self.max_work} iterations x executions")
        self.stops[run_id] = threading.Event()
        self.threads[run_id] = threading.Thread(target=self._train, args=(run, run_id), daemon=True)
        self.threads[run_id].start()

    def cancel(self, run_id: str) -> None:
        if run_id in self.stops:  # runs of an earlier gateway process were never ours
            self.stops[run_id].set()

    def close(self) -> None:
        for stop in self.stops.values():
            stop.set()
        self.gate.set()
        for thread in self.threads.values():
            thread.join(timeout=30)

    def _train(self, run: RunRequest, run_id: str) -> None:
        runs = self.registry.runs

        def progress(iteration: int, total: int) -> None:
            if iteration % self.report_every == 0 or iteration == run.iterations:
                runs.report_progress(run_id, iteration, run.iterations)
                self.gate.wait()
            if self.stops[run_id].is_set():
                raise Cancelled

        try:
            theta0 = None
            if run.warm_start is not None:
                stored = self.registry.policies.get(run.warm_start)
                theta0 = np.asarray(PolicyFile.model_validate_json(stored.body).theta)
            n_states = load_scenario(run.scenario).lattice().n_states
            policy = train_policy(seed=run.seed, starts=tuple(e % n_states for e in range(run.executions)),
                                  iterations=run.iterations, run_id=run_id, robots=tuple(run.robots), theta0=theta0,
                                  progress=progress, scenario_name=run.scenario)
            meta, _ = self.registry.policies.add(policy)
            runs.finish(run_id, meta.id, None)
        except Cancelled:
            return
        except Exception as exc:  # a real learner reports its failures the same way
            runs.finish(run_id, None, f"{type(exc).__name__}: {exc}")


def api_settings(tmp_path: Path, **overrides) -> ApiSettings:
    """A gateway over a fresh database in tmp_path, with the test token."""
    return ApiSettings(**{"db": tmp_path / "registry.db", "api_token": TOKEN, **overrides})




@contextmanager
def gateway_process(db: Path, port: int, timeout: float = 90.0) -> Iterator[subprocess.Popen]:
    """`tendril api` as an operator starts it, on 127.0.0.1:port, ready when /health answers."""
    env = {**os.environ, "TENDRIL_DB": str(db), "TENDRIL_API_TOKEN": TOKEN}
    process = subprocess.Popen([str(Path(sys.executable).parent / "tendril"), "api", "--port", str(port)], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/health", timeout=1.0).status_code == 200:
                    break
            except httpx.TransportError:
                if process.poll() is not None or time.monotonic() > deadline:
                    if process.poll() is None:  # still starting: stop it, or reading its stderr waits forever
                        process.kill()
                    error = process.stderr.read().decode()[-2000:]
                    raise RuntimeError(f"tendril api did not come up: {error}") from None
                time.sleep(0.05)
        yield process
    finally:
        if process.poll() is None:
            process.terminate()
            process.wait(timeout=15)
        process.stderr.close()
