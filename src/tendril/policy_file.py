"""The policy file: what a training run produces and the registry stores (JSON, no pickle).

It carries everything needed to use the policy again without the learner:
theta and w, the scenario and its lattice, the learner's memory of features
and blocked transitions, the action-probability table, theta against
iteration, and where it all came from (provenance).

theta against iteration is kept to at most MAX_THETA_HISTORY points, so that
a run of any length (the gateway accepts up to 10^7 iterations) gives a file
of bounded size: see history_indices for which points.
"""

from __future__ import annotations

import base64
import binascii
import json
from datetime import datetime, timezone
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from . import __version__
from tendril.core.features import NO_GOAL_CENTRE_DISTANCE, FeatureMemory
from tendril.core.qac import policy_table
from tendril.core.tables import merged_memory
from tendril.core.scenario import Scenario
from .wire import check_robot_id

FORMAT = "tendril.policy/1"
MAX_THUMBNAIL_CHARS = 65_536
# 2000 points of 3 floats are about 120 KB of JSON and plenty for a plot of theta against iteration.
MAX_THETA_HISTORY = 2000


def _is_png(text: str) -> bool:
    try:
        return base64.b64decode(text, validate=True).startswith(b"\x89PNG\r\n\x1a\n")
    except (ValueError, binascii.Error):
        return False
Vec3 = tuple[float, float, float]
# theta and w have one component per feature: the paper's three, or four with the centring feature dC
Theta = tuple[float, float, float] | tuple[float, float, float, float]


class Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Provenance(Frozen):
    run_id: str = Field(min_length=1, max_length=200)
    seed: int
    alpha: float
    beta: float
    gamma: float
    iterations: int = Field(ge=0, description="iterations each execution ran")
    executions: int = Field(1, ge=1)
    robot: list[str] = Field(min_length=1, description="robot ids the executions ran on (tendril.wire.ROBOT_ID_PATTERN)")
    link_profile: str = "none"
    package_version: str = __version__
    converged_at: list[int | None] | None = None
    warm_start_from: str | None = Field(None, description="the policy whose theta started this run")
    started_at: datetime | None = None
    finished_at: datetime | None = None

    @field_validator("robot")
    @classmethod
    def _robot_ids(cls, robots: list[str]) -> list[str]:
        # robot ids from a file end up in key expressions, file names and headers: the wire's rule holds here too
        return [check_robot_id(robot) for robot in robots]


class Memory(Frozen):
    """The learner's knowledge: features per state (null = never observed), blocked moves."""

    I_avg: list[float | None]
    S_obj: list[float | None]
    blocked: list[tuple[int, int]] = Field(default_factory=list, description="[state, action], 0-based")
    # Only with the centring feature; left out when absent, so a 3-feature policy's file stays as it was.
    C: list[float | None] | None = Field(None, exclude_if=lambda c: c is None,
                                         description="per state, the goal's distance from the image centre "
                                                     "(null = never observed); present exactly with feature dC")


class Execution(Frozen):
    theta: Theta
    w: Theta
    start_state: int = Field(ge=0)
    final_state: int = Field(ge=0)


class ActionTable(Frozen):
    """Table I's layout: percent[action][state]."""

    actions: list[str]
    states: list[str]
    percent: list[list[float]]


class PolicyFile(Frozen):
    format: Literal["tendril.policy/1"] = FORMAT
    theta: Theta = Field(description="[dI_avg, dS_obj, B] coefficients, then dC's with the centring feature "
                                     "(scenario.learning.features; mean over executions)")
    w: Theta
    scenario: Scenario
    lattice: dict
    memory: Memory
    table: ActionTable
    executions: list[Execution] = Field(min_length=1)
    theta_history: list[Theta] = Field(default_factory=list, max_length=MAX_THETA_HISTORY,
                                      description="mean theta against iteration; at most MAX_THETA_HISTORY points, "
                                                  "spread evenly from the first iteration to the last")
    thumbnails: dict[str, str] = Field(default_factory=dict,
                                       description="state name -> base64 PNG of the tip camera's view, as the robot sent it")
    provenance: Provenance

    @field_validator("theta_history", mode="before")
    @classmethod
    def _bounded_history(cls, history: object) -> object:
        # refused before its points are validated, which for an oversized file is most of the work
        if isinstance(history, list) and len(history) > MAX_THETA_HISTORY:
            raise ValueError(f"theta_history has {len(history)} points; a policy file keeps at most "
                             f"{MAX_THETA_HISTORY} (build_policy_file downsamples a longer history)")
        return history

    @field_validator("lattice")
    @classmethod
    def _storable(cls, lattice: dict) -> dict:
        # free-form, so nothing else checks it: a NaN or a lone surrogate would fail only when stored
        try:
            json.dumps(lattice, ensure_ascii=False, allow_nan=False).encode()
        except ValueError as exc:  # UnicodeEncodeError is one
            raise ValueError(f"lattice must be JSON of finite numbers and valid Unicode text ({exc})") from None
        return lattice

    @model_validator(mode="after")
    def _consistent(self) -> PolicyFile:
        lat = self.scenario.lattice()
        n, a = lat.n_states, lat.n_actions
        if self.lattice.get("n_states") != n or self.lattice.get("n_actions") != a:
            raise ValueError(f"lattice says {self.lattice.get('n_states')} states and "
                             f"{self.lattice.get('n_actions')} actions; the scenario's has {n} and {a}")
        if len(self.memory.I_avg) != n or len(self.memory.S_obj) != n:
            raise ValueError(f"memory.I_avg and memory.S_obj need {n} entries, one per state")
        for v in self.memory.I_avg + self.memory.S_obj:
            if v is not None and not 0.0 <= v <= 1.0:
                raise ValueError("memory features must lie in [0, 1]")
        bad = [b for b in self.memory.blocked if not (0 <= b[0] < n and 0 <= b[1] < a)]
        if bad:
            raise ValueError(f"memory.blocked entries {bad[:3]} are outside {n} states x {a} actions")
        self._check_features(n)
        t = self.table
        if t.states != lat.state_names or t.actions != lat.action_names:
            raise ValueError("table.states and table.actions must be the lattice's names")
        if len(t.percent) != a or any(len(row) != n for row in t.percent):
            raise ValueError(f"table.percent must be {a} rows (actions) x {n} columns (states)")
        if any(e.start_state >= n or e.final_state >= n for e in self.executions):
            raise ValueError(f"execution states must lie in 0..{n - 1}")
        known = set(t.states)  # a set: a list scan per thumbnail is quadratic in a large lattice
        for name, image in self.thumbnails.items():
            if name not in known:
                raise ValueError(f"thumbnails names state {name!r}, not one of the lattice's")
            if len(image) > MAX_THUMBNAIL_CHARS or not _is_png(image):
                raise ValueError(f"thumbnail of {name} is not a base64 PNG of at most {MAX_THUMBNAIL_CHARS} characters")
        return self

    def _check_features(self, n_states: int) -> None:
        """theta, w and the memory hold what the scenario's learning.features name: 3 or 4 components."""
        features = self.scenario.learning.features
        vectors = [("theta", self.theta), ("w", self.w)] + [(f"executions[{k}].theta", e.theta)
                                                             for k, e in enumerate(self.executions)]
        vectors += [(f"executions[{k}].w", e.w) for k, e in enumerate(self.executions)]
        vectors += [(f"theta_history[{k}]", row) for k, row in enumerate(self.theta_history)]
        for name, vector in vectors:
            if len(vector) != len(features):
                raise ValueError(f"{name} has {len(vector)} components; scenario.learning.features names "
                                 f"{len(features)} ({', '.join(features)})")
        centring = self.scenario.learning.centring
        if centring != (self.memory.C is not None):
            raise ValueError("memory.C is there exactly when scenario.learning.features names 'dC'")
        if self.memory.C is not None:
            if len(self.memory.C) != n_states:
                raise ValueError(f"memory.C needs {n_states} entries, one per state")
            if any(v is not None and not 0.0 <= v <= 1.0 for v in self.memory.C):
                raise ValueError("memory.C must lie in [0, 1]")

    def feature_memory(self) -> FeatureMemory:
        lat = self.scenario.lattice()
        mem = FeatureMemory.empty(lat, centring=self.memory.C is not None)
        if mem.centre is not None:  # a state first seen later is seen without the goal until it says otherwise
            mem.centre[:] = NO_GOAL_CENTRE_DISTANCE
        for k, (i, s) in enumerate(zip(self.memory.I_avg, self.memory.S_obj)):
            if i is not None and s is not None:
                mem.seen[k], mem.i_avg[k], mem.s_obj[k] = True, i, s
                if mem.centre is not None and self.memory.C[k] is not None:
                    mem.centre[k] = self.memory.C[k]
        for s, a in self.memory.blocked:
            mem.blocked[s, a] = True
        return mem

    def theta_iterations(self) -> list[int]:
        """The iteration of each point of theta_history (it starts at iteration 0 and ends at the last)."""
        return history_iterations(len(self.theta_history), self.provenance.iterations)

    def probabilities(self) -> np.ndarray:
        """pi(a|s) of the stored theta and memory, (n_states, n_actions)."""
        return policy_table(self.scenario.lattice(), self.feature_memory(), np.asarray(self.theta))


def history_iterations(points: int, iterations: int) -> list[int]:
    """The iteration of each of ``points`` theta_history points of a run of ``iterations`` iterations."""
    runs = iterations + 1
    if points >= runs or points < 2:  # every iteration kept, or a file that counts otherwise
        return list(range(points))
    return history_indices(runs, points).tolist()


def history_indices(total: int, keep: int = MAX_THETA_HISTORY) -> np.ndarray:
    """Which of ``total`` points of a history a policy file keeps: all of them when there are at
    most ``keep``, else ``keep`` points spread evenly, point k being rint(k * (total - 1) / (keep - 1)),
    so the first and the last are always kept."""
    if total <= keep:
        return np.arange(total)
    if keep < 2:
        raise ValueError(f"keeping the first and last of {total} points needs keep >= 2, not {keep}")
    return np.rint(np.linspace(0, total - 1, keep)).astype(int)


def build_policy_file(scenario: Scenario, thetas: np.ndarray, ws: np.ndarray, memories: list[FeatureMemory],
                      start_states: list[int], final_states: list[int], theta_history: np.ndarray | None,
                      provenance: Provenance, thumbnails: dict[str, str] | None = None) -> PolicyFile:
    """Assemble a policy file from K executions' final state.

    theta_history (iterations + 1 rows of mean theta) is downsampled to MAX_THETA_HISTORY points by
    history_indices: every point when there are that few, else evenly spread ones, first and last kept.
    """
    lat = scenario.lattice()
    mem = merged_memory(memories)
    tables = policy_table(lat, mem, np.asarray(thetas))  # Table I's scene reading (core/tables.py)
    rows = (np.zeros((0, len(scenario.learning.features))) if theta_history is None
            else np.asarray(theta_history, dtype=float))
    history = [tuple(map(float, row)) for row in rows[history_indices(len(rows))]]
    return PolicyFile(
        theta=tuple(map(float, np.mean(thetas, axis=0))),
        w=tuple(map(float, np.mean(ws, axis=0))),
        scenario=scenario,
        lattice=lat.describe(),
        memory=Memory(
            I_avg=[float(v) if s else None for v, s in zip(mem.i_avg, mem.seen)],
            S_obj=[float(v) if s else None for v, s in zip(mem.s_obj, mem.seen)],
            blocked=[(int(s), int(a)) for s, a in zip(*np.nonzero(mem.blocked))],
            C=None if mem.centre is None else [float(v) if s else None for v, s in zip(mem.centre, mem.seen)],
        ),
        table=ActionTable(actions=lat.action_names, states=lat.state_names,
                          percent=np.round(tables.mean(axis=0).T * 100.0, 4).tolist()),
        executions=[Execution(theta=tuple(map(float, t)), w=tuple(map(float, w)), start_state=int(s0), final_state=int(s1))
                    for t, w, s0, s1 in zip(thetas, ws, start_states, final_states)],
        theta_history=history,
        thumbnails=thumbnails or {},
        provenance=provenance,
    )


def utc_now() -> datetime:
    return datetime.now(timezone.utc)
