"""The state lattice and action set of Sec. II.A.

Every section contributes a bending-angle DoF (kappa, given as a bending angle)
and, when it lists bending planes, a bending-plane DoF (phi). States are all
combinations of the DoF values, ``(n_kappa * n_phi) ** i`` of them; actions move
one DoF one step (-1, 0, +1), ``3 * n_DoF_total`` of them, the same set in
every state. The numbering is documented in ``docs/lattice.md``:

* DoFs are ordered section by section, kappa before phi;
* a state's index is the row-major (C order) ravel of its DoF indices, first
  DoF most significant; state ``k`` is named ``S{k+1}``;
* actions come DoF by DoF, each as (-1, 0, +1) in index space.

For the planar two-section scenario this gives Table I exactly: a 3 x 5 grid,
rows the proximal section, columns the distal one, actions up, stay, down,
left, stay, right.

A lattice has at most MAX_STATES states and MAX_DOF_VALUES values per DoF.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

OFF_LATTICE = -1
STEPS = (-1, 0, 1)

# The learner, the gateway and the renderer allocate per state (features,
# policy tables, images) and per state x action (the neighbour table), so a
# lattice beyond these bounds would cost gigabytes and minutes. The paper's
# lattices have 15 and 135 states.
MAX_STATES = 100_000
MAX_DOF_VALUES = 64
STATE_NAME = re.compile(r"S([1-9][0-9]*)")  # S1, S2, ...: no sign, no leading zeros


def lattice_size(sizes: Sequence[int]) -> int:
    """How many states a lattice with these DoF sizes has: the product of the sizes."""
    return math.prod(sizes)


def check_lattice_size(sizes: Sequence[int]) -> None:
    """ValueError when DoFs of these sizes make a lattice beyond MAX_DOF_VALUES or MAX_STATES.

    Computed from the sizes alone, so a refused lattice allocates nothing.
    """
    widest = max(sizes, default=0)
    if widest > MAX_DOF_VALUES:
        raise ValueError(f"a DoF has {widest} values; at most {MAX_DOF_VALUES} are allowed")
    n = lattice_size(sizes)
    if n > MAX_STATES:
        raise ValueError(f"the lattice would have {n} states ({' x '.join(map(str, sizes))}); "
                         f"at most {MAX_STATES} are allowed")


@dataclass(frozen=True)
class Dof:
    """One degree of freedom: a section's bending angle or its bending plane."""

    section: int
    kind: str  # "kappa" or "phi"
    values_deg: tuple[float, ...]
    wrap: bool = False  # a circular DoF (bending plane covering 360 deg) wraps

    @property
    def size(self) -> int:
        return len(self.values_deg)


@dataclass(frozen=True)
class Lattice:
    """The discrete configuration space, with each section's arc length."""

    dofs: tuple[Dof, ...]
    section_lengths: tuple[float, ...]
    action_labels: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not self.dofs:
            raise ValueError("a lattice needs at least one DoF")
        if any(d.size < 1 for d in self.dofs):
            raise ValueError("every DoF needs at least one value")
        check_lattice_size(self.shape)
        if self.action_labels is not None and len(self.action_labels) != self.n_actions:
            raise ValueError(f"{len(self.action_labels)} action labels given for {self.n_actions} actions")

    @property
    def n_sections(self) -> int:
        return len(self.section_lengths)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(d.size for d in self.dofs)

    @property
    def n_states(self) -> int:
        return lattice_size(self.shape)

    @property
    def n_actions(self) -> int:
        return len(STEPS) * len(self.dofs)

    @property
    def state_names(self) -> list[str]:
        """Every state's name, in index order; for one state use state_name (no list is built)."""
        return [self.state_name(k) for k in range(self.n_states)]

    def state_name(self, state: int) -> str:
        """The name of 0-based state ``state``: ``S{state + 1}``."""
        self._check_state(state)
        return f"S{state + 1}"

    def state_index(self, name: str) -> int:
        """The 0-based index of a state name (``S1`` is 0); ValueError for a name not on the lattice."""
        match = STATE_NAME.fullmatch(name)
        if match is None or int(match.group(1)) > self.n_states:
            raise ValueError(f"{name!r} is not a state of this lattice (S1..S{self.n_states})")
        return int(match.group(1)) - 1

    @property
    def action_names(self) -> list[str]:
        if self.action_labels is not None:
            return list(self.action_labels)
        sign = {-1: "-", 0: "=", 1: "+"}
        return [f"s{d.section + 1}.{d.kind}{sign[step]}" for d in self.dofs for step in STEPS]

    def action_dof(self, action: int) -> tuple[int, int]:
        """(DoF index, step) of an action."""
        self._check_action(action)
        return action // len(STEPS), STEPS[action % len(STEPS)]

    @cached_property
    def stay_actions(self) -> np.ndarray:
        """Boolean mask of the actions that keep every DoF where it is (a = 0)."""
        return np.array([STEPS[a % len(STEPS)] == 0 for a in range(self.n_actions)])

    def coords(self, state: int) -> tuple[int, ...]:
        self._check_state(state)
        return tuple(int(c) for c in np.unravel_index(state, self.shape))

    def index(self, coords: tuple[int, ...]) -> int:
        return int(np.ravel_multi_index(coords, self.shape))

    def neighbour(self, state: int, action: int) -> int:
        """The state an action leads to, or OFF_LATTICE when it leaves the lattice."""
        self._check_state(state)
        self._check_action(action)
        return int(self.neighbours[state, action])

    @cached_property
    def neighbours(self) -> np.ndarray:
        """``neighbours[s, a]``: target state, OFF_LATTICE (-1) beyond a limit."""
        table = np.full((self.n_states, self.n_actions), OFF_LATTICE, dtype=np.int64)
        # every state's DoF indices at once, (n_dofs, n_states) in ravel order: one pass per action,
        # not per state and action, so the largest lattice allowed takes milliseconds
        here = np.indices(self.shape).reshape(len(self.dofs), -1)
        for a in range(self.n_actions):
            d, step = a // len(STEPS), STEPS[a % len(STEPS)]
            moved = here[d] + step
            if self.dofs[d].wrap:
                moved %= self.dofs[d].size
            inside = (moved >= 0) & (moved < self.dofs[d].size)
            target = here[:, inside].copy()
            target[d] = moved[inside]
            table[inside, a] = np.ravel_multi_index(tuple(target), self.shape)
        table.setflags(write=False)
        return table

    def configuration(self, state: int) -> list[tuple[float, float]]:
        """Per section, (bending angle, bending-plane angle) in radians."""
        coords = self.coords(state)
        config = [[0.0, 0.0] for _ in range(self.n_sections)]
        for dof, c in zip(self.dofs, coords):
            config[dof.section][0 if dof.kind == "kappa" else 1] = float(np.deg2rad(dof.values_deg[c]))
        return [(b, p) for b, p in config]

    def curvatures(self, state: int) -> list[float]:
        """kappa = bending angle / arc length, per section (Sec. III.B)."""
        return [b / length for (b, _), length in zip(self.configuration(state), self.section_lengths)]

    def describe(self) -> dict:
        return {
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "shape": list(self.shape),
            "dofs": [
                {"section": d.section, "kind": d.kind, "values_deg": list(d.values_deg), "wrap": d.wrap}
                for d in self.dofs
            ],
            "section_lengths": list(self.section_lengths),
            "states": self.state_names,
            "actions": self.action_names,
        }

    def _check_state(self, state: int) -> None:
        if not 0 <= state < self.n_states:
            raise ValueError(f"state {state} is outside 0..{self.n_states - 1}")

    def _check_action(self, action: int) -> None:
        if not 0 <= action < self.n_actions:
            raise ValueError(f"action {action} is outside 0..{self.n_actions - 1}")
