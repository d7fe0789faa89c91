"""Server-side SVG of a policy's state graph (the paper's Fig. 2); theta plots are in figures_theta.

Layout of the graph: the lattice's DoFs are split in two halves, the first
giving rows and the second columns, nested like the digits of a number (the
last DoF of each half moves one cell, the one before it one block of cells).
For the planar lattice this is docs/lattice.md's 3 x 5 grid, S1..S5 on top.
A lattice too big to read whole (the spatial one's 135 states) is drawn one
slice at a time: the earlier sections held at one configuration, the last
section's DoFs free (``Slicing``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape

import numpy as np

from tendril.core.lattice import OFF_LATTICE, Lattice
from tendril.policy_file import PolicyFile

from .figures_theta import theta_plot  # noqa: F401  (its old home: callers import it from here)

BLOCK_GAP = 0.6  # cells of space between blocks of an outer DoF
LOW, HIGH = (203, 213, 225), (12, 74, 140)  # arrow colour at probability 0 and 1
SMALL_LATTICE = 40  # states up to which every move is drawn and labelled, and the graph is not sliced


@dataclass(frozen=True)
class Layout:
    cell: float
    margin: float
    positions: np.ndarray  # (n_states, 2) pixel centres
    width: float
    height: float


def axis_positions(sizes: list[int], coords: np.ndarray) -> np.ndarray:
    """Cell positions along one axis of the nested grid, in cells."""
    steps, step = [], 1.0
    for size in reversed(sizes):
        steps.append(step)
        step = step * size + BLOCK_GAP
    steps.reverse()
    return coords @ np.asarray(steps) if sizes else np.zeros(len(coords))


def grid_layout(shape: list[int], max_width: float = 980.0) -> Layout:
    half = len(shape) // 2
    rows, cols = shape[:half], shape[half:]
    coords = np.array(list(np.ndindex(*shape)), dtype=float).reshape(-1, len(shape))
    y, x = axis_positions(rows, coords[:, :half]), axis_positions(cols, coords[:, half:])
    cell = float(np.clip(max_width / (x.max() + 1), 40.0, 160.0))
    margin = cell * 0.55
    positions = np.stack([margin + x * cell, margin + y * cell], axis=1)
    return Layout(cell, margin, positions, 2 * margin + x.max() * cell, 2 * margin + y.max() * cell)


def colour(p: float) -> str:
    r, g, b = (round(lo + (hi - lo) * p) for lo, hi in zip(LOW, HIGH))
    return f"rgb({r},{g},{b})"


def move_arrow(start: np.ndarray, end: np.ndarray, p: float, radius: float, cell: float, label: str,
               show_value: bool) -> str:
    """An arrow from one state to a neighbour, on its own lane so the way back does not cover it."""
    along = (end - start) / np.linalg.norm(end - start)
    normal = np.array([-along[1], along[0]])
    lane = normal * radius * 0.28
    distance = float(np.linalg.norm(end - start))
    # a neighbour further than one cell (an outer DoF, a wrap-around) gets a curve, clear of the cells between
    bend = normal * (0.0 if distance < 1.5 * cell else 0.25 * distance)
    control = (start + end) / 2 + lane + bend
    a = start + lane + (control - start - lane) / np.linalg.norm(control - start - lane) * radius
    b = end + lane + (control - end - lane) / np.linalg.norm(control - end - lane) * (radius + 2)
    head_dir = (b - control) / np.linalg.norm(b - control)
    head_normal = np.array([-head_dir[1], head_dir[0]])
    size = radius * (0.2 + 0.12 * p)
    tip, base = b + head_dir * size * 0.2, b - head_dir * size
    head = [tip, base + head_normal * size * 0.55, base - head_normal * size * 0.55]
    width = radius * (0.035 + 0.16 * p)
    opacity = 0.35 + 0.65 * p
    col = colour(p)
    path = f"M{a[0]:.1f},{a[1]:.1f} Q{control[0]:.1f},{control[1]:.1f} {b[0]:.1f},{b[1]:.1f}"
    parts = [f'<g class="move" data-p="{p:.4f}" opacity="{opacity:.2f}"><title>{escape(label)}</title>',
             f'<path d="{path}" fill="none" stroke="{col}" stroke-width="{width:.2f}" stroke-linecap="round"/>',
             f'<polygon points="{" ".join(f"{q[0]:.1f},{q[1]:.1f}" for q in head)}" fill="{col}"/>']
    if show_value and p >= 0.05:
        mid = 0.25 * (a + b) + 0.5 * control + lane * 1.6
        parts.append(f'<text class="move-value" x="{mid[0]:.1f}" y="{mid[1]:.1f}" '
                     f'font-size="{radius * 0.3:.1f}">{100 * p:.0f}%</text>')
    parts.append("</g>")
    return "".join(parts)


@dataclass(frozen=True)
class Slicing:
    """A big lattice one slice at a time: every section but the last held at one configuration (a slice),
    the last section's DoFs drawn, as a grid of its bending plane (rows) by its bending angle (columns)."""

    lattice: Lattice
    fixed: tuple[int, ...]  # DoF indices held in a slice, in lattice order
    free: tuple[int, ...]  # DoF indices drawn, in layout order (rows first)

    @classmethod
    def of(cls, lattice: Lattice) -> Slicing | None:
        """How to slice a lattice, or None for one that is drawn whole (small, or of one section)."""
        last = lattice.dofs[-1].section
        if lattice.n_states <= SMALL_LATTICE or all(d.section == last for d in lattice.dofs):
            return None
        fixed = tuple(i for i, d in enumerate(lattice.dofs) if d.section != last)
        free = tuple(i for i, d in enumerate(lattice.dofs) if d.section == last)
        return cls(lattice, fixed, free[::-1])  # phi before kappa: the angle runs along the wide side

    @property
    def count(self) -> int:
        return int(np.prod([self.lattice.shape[d] for d in self.fixed]))

    @property
    def shape(self) -> list[int]:
        return [self.lattice.shape[d] for d in self.free]

    def states(self, k: int) -> np.ndarray:
        """The states of slice ``k``, row-major over ``shape``."""
        held = np.unravel_index(k, [self.lattice.shape[d] for d in self.fixed])
        grid = np.indices(self.shape).reshape(len(self.free), -1)
        coords = np.zeros((len(self.lattice.dofs), grid.shape[1]), dtype=np.int64)
        coords[list(self.fixed)] = np.asarray(held, dtype=np.int64)[:, None]
        coords[list(self.free)] = grid
        return np.ravel_multi_index(tuple(coords), self.lattice.shape)

    def slice_of(self, state: int) -> int:
        coords = np.unravel_index(state, self.lattice.shape)
        return int(np.ravel_multi_index([coords[d] for d in self.fixed], [self.lattice.shape[d] for d in self.fixed]))

    def label(self, k: int, section_names: list[str]) -> str:
        """The configuration slice ``k`` holds, "κ -90°, φ 120°"; with section names when it holds several."""
        held = np.unravel_index(k, [self.lattice.shape[d] for d in self.fixed])
        named = len({self.lattice.dofs[d].section for d in self.fixed}) > 1
        return ", ".join(f"{section_names[self.lattice.dofs[d].section] + ' ' if named else ''}"
                         f"{dof_symbol(self.lattice, d)} {self.lattice.dofs[d].values_deg[int(c)]:g}°"
                         for d, c in zip(self.fixed, held))


def dof_symbol(lattice: Lattice, d: int) -> str:
    return "κ" if lattice.dofs[d].kind == "kappa" else "φ"


def state_node(name: str, centre: np.ndarray, radius: float, stay: float, s_obj: float | None,
               detailed: bool, elsewhere: float = 0.0) -> str:
    """A state: its name, the stay probability (ring and text), S_obj when it sees the goal, and in a slice
    the probability of moving to another slice (``elsewhere``)."""
    seen = s_obj is not None
    goal = seen and s_obj > 0
    kind = "goal" if goal else "seen" if seen else "unseen"
    x, y = centre
    title = f"{name}: stay {100 * stay:.1f}%" + (f", S_obj {s_obj:.2f}" if seen else ", never observed")
    if elsewhere:
        title += f", to other slices {100 * elsewhere:.1f}%"
    parts = [f'<g class="state {kind}" data-state="{name}"><title>{escape(title)}</title>',
             f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{radius:.1f}"/>']
    # the ring's arc length is the stay probability, like a gauge around the state
    circumference = 2 * math.pi * radius * 0.82
    parts.append(f'<circle class="stay-ring" cx="{x:.1f}" cy="{y:.1f}" r="{radius * 0.82:.1f}" '
                 f'stroke-dasharray="{circumference * stay:.1f} {circumference:.1f}" '
                 f'transform="rotate(-90 {x:.1f} {y:.1f})"/>')
    font = radius * 0.38
    lines = [("name", name, font)]
    if detailed:
        lines.append(("stay", f"stay {100 * stay:.0f}%", font * 0.62))
        if goal:
            lines.append(("sobj", f"S_obj {s_obj:.2f}", font * 0.58))
        if elsewhere >= 0.005:
            lines.append(("elsewhere", f"slices {100 * elsewhere:.0f}%", font * 0.58))
    height = sum(size * 1.15 for _, _, size in lines)
    top = y - height / 2
    for cls, text, size in lines:  # stacked around the centre, however many there are
        top += size * 1.15
        parts.append(f'<text class="{cls}" x="{x:.1f}" y="{top - size * 0.25:.1f}" font-size="{size:.1f}">{text}</text>')
    parts.append("</g>")
    return "".join(parts)


def state_graph(policy: PolicyFile, slice_index: int | None = None) -> str:
    """States as nodes on the lattice grid, moves as arrows shaded by pi(a|s), the goal's states in gold.

    A sliced lattice (Slicing.of) shows slice ``slice_index`` (default: the one of the state that sees the
    goal best); a move into another slice is no arrow but part of its state's "slices" percentage.
    """
    lattice = policy.scenario.lattice()
    slicing = Slicing.of(lattice)
    if slicing is None:
        states, shape = np.arange(lattice.n_states), list(lattice.shape)
    else:
        states, shape = slicing.states(default_slice(policy, slicing) if slice_index is None else slice_index), \
            slicing.shape
    layout = grid_layout(shape)
    position = {int(s): layout.positions[i] for i, s in enumerate(states)}
    percent = np.asarray(policy.table.percent) / 100.0  # (actions, states)
    radius = layout.cell * 0.3
    small = len(states) <= SMALL_LATTICE
    arrows, nodes = [], []
    action_names = lattice.action_names  # built on each access: once here, not per arrow
    stay = percent[lattice.stay_actions].sum(axis=0)
    for s in map(int, states):
        elsewhere = 0.0
        for a in range(lattice.n_actions):
            t = int(lattice.neighbours[s, a])
            p = float(percent[a, s])
            if t == OFF_LATTICE or t == s:
                continue
            if t not in position:
                elsewhere += p
                continue
            if not small and p < 0.02:
                continue  # large graphs: only the moves that matter, or the figure is a hairball
            label = f"{lattice.state_name(s)} → {lattice.state_name(t)} ({action_names[a]}): {100 * p:.1f}%"
            arrows.append(move_arrow(position[s], position[t], p, radius, layout.cell, label, small))
        nodes.append(state_node(lattice.state_name(s), position[s], radius, float(min(stay[s], 1.0)),
                                policy.memory.S_obj[s], small, min(elsewhere, 1.0)))
    return (f'<svg class="state-graph" viewBox="0 0 {layout.width:.0f} {layout.height:.0f}" '
            f'width="{layout.width:.0f}" height="{layout.height:.0f}" role="img" '
            f'aria-label="state graph of the policy">{"".join(arrows)}{"".join(nodes)}</svg>')


def default_slice(policy: PolicyFile, slicing: Slicing) -> int:
    """The slice of the state that sees the goal best; the first when no state has seen it."""
    s_obj = [-1.0 if v is None else v for v in policy.memory.S_obj]
    return slicing.slice_of(int(np.argmax(s_obj))) if max(s_obj) > 0 else 0
