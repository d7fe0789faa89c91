"""Server-side SVG figures of a policy: its state graph (the paper's Fig. 2) and theta against iteration.

Layout of the graph: the lattice's DoFs are split in two halves, the first
giving rows and the second columns, nested like the digits of a number (the
last DoF of each half moves one cell, the one before it one block of cells).
For the planar lattice this is docs/lattice.md's 3 x 5 grid, S1..S5 on top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape

import numpy as np

from tendril.core.lattice import OFF_LATTICE
from tendril.policy_file import PolicyFile

BLOCK_GAP = 0.6  # cells of space between blocks of an outer DoF
LOW, HIGH = (203, 213, 225), (12, 74, 140)  # arrow colour at probability 0 and 1
THETA_COLOURS = ("#1f77b4", "#d62728", "#2ca02c")
THETA_LABELS = ("θ₁  ΔI_avg", "θ₂  ΔS_obj", "θ₃  B (move)")
MAX_PLOT_POINTS = 800
SMALL_LATTICE = 40  # states up to which every move is drawn and labelled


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


def state_node(name: str, centre: np.ndarray, radius: float, stay: float, s_obj: float | None,
               detailed: bool) -> str:
    seen = s_obj is not None
    goal = seen and s_obj > 0
    kind = "goal" if goal else "seen" if seen else "unseen"
    x, y = centre
    title = f"{name}: stay {100 * stay:.1f}%" + (f", S_obj {s_obj:.2f}" if seen else ", never observed")
    parts = [f'<g class="state {kind}" data-state="{name}"><title>{escape(title)}</title>',
             f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{radius:.1f}"/>']
    # the ring's arc length is the stay probability, like a gauge around the state
    circumference = 2 * math.pi * radius * 0.82
    parts.append(f'<circle class="stay-ring" cx="{x:.1f}" cy="{y:.1f}" r="{radius * 0.82:.1f}" '
                 f'stroke-dasharray="{circumference * stay:.1f} {circumference:.1f}" '
                 f'transform="rotate(-90 {x:.1f} {y:.1f})"/>')
    font = radius * 0.38
    if detailed:
        lift = radius * 0.14 if goal else 0.0  # room for a third line
        parts.append(f'<text class="name" x="{x:.1f}" y="{y - radius * 0.12 - lift:.1f}" '
                     f'font-size="{font:.1f}">{name}</text>')
        parts.append(f'<text class="stay" x="{x:.1f}" y="{y + radius * 0.3 - lift:.1f}" font-size="{font * 0.62:.1f}">'
                     f'stay {100 * stay:.0f}%</text>')
        if goal:
            parts.append(f'<text class="sobj" x="{x:.1f}" y="{y + radius * 0.62 - lift:.1f}" '
                         f'font-size="{font * 0.58:.1f}">S_obj {s_obj:.2f}</text>')
    else:
        parts.append(f'<text class="name" x="{x:.1f}" y="{y + font * 0.35:.1f}" font-size="{font:.1f}">{name}</text>')
    parts.append("</g>")
    return "".join(parts)


def state_graph(policy: PolicyFile) -> str:
    """States as nodes on the lattice grid, moves as arrows shaded by pi(a|s), the goal's states in gold."""
    lattice = policy.scenario.lattice()
    layout = grid_layout(list(lattice.shape))
    percent = np.asarray(policy.table.percent) / 100.0  # (actions, states)
    radius = layout.cell * 0.3
    small = lattice.n_states <= SMALL_LATTICE
    arrows, nodes = [], []
    action_names = lattice.action_names  # built on each access: once here, not per arrow
    for s in range(lattice.n_states):
        for a in range(lattice.n_actions):
            t = int(lattice.neighbours[s, a])
            p = float(percent[a, s])
            if t == OFF_LATTICE or t == s or (not small and p < 0.02):
                continue  # large lattices: only the moves that matter, or the figure is a hairball
            label = f"{lattice.state_name(s)} → {lattice.state_name(t)} ({action_names[a]}): {100 * p:.1f}%"
            arrows.append(move_arrow(layout.positions[s], layout.positions[t], p, radius, layout.cell, label, small))
    stay = percent[lattice.stay_actions].sum(axis=0)
    for s, name in enumerate(lattice.state_names):
        nodes.append(state_node(name, layout.positions[s], radius, float(min(stay[s], 1.0)),
                                policy.memory.S_obj[s], small))
    return (f'<svg class="state-graph" viewBox="0 0 {layout.width:.0f} {layout.height:.0f}" '
            f'width="{layout.width:.0f}" height="{layout.height:.0f}" role="img" '
            f'aria-label="state graph of the policy">{"".join(arrows)}{"".join(nodes)}</svg>')


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / count
    step = 10 ** math.floor(math.log10(raw))
    step *= next(m for m in (1, 2, 2.5, 5, 10) if m * step >= raw)
    first = math.ceil(lo / step) * step
    return [first + i * step for i in range(int((hi - first) / step + 1e-9) + 1)]


def theta_plot(policy: PolicyFile, width: float = 900.0, height: float = 330.0) -> str:
    """theta_history: three lines against iteration."""
    history = np.asarray(policy.theta_history, dtype=float).reshape(-1, 3)
    if len(history) == 0:
        return '<p class="empty">The learner kept no theta history for this policy.</p>'
    stride = max(1, math.ceil(len(history) / MAX_PLOT_POINTS))
    plotted = np.append(np.arange(0, len(history), stride), len(history) - 1)
    at = np.asarray(policy.theta_iterations(), dtype=float)  # a long run's history is downsampled
    last = max(float(at[-1]), 1.0)
    left, right, top, bottom = 64.0, 170.0, 16.0, 44.0
    lo, hi = float(history.min()), float(history.max())
    pad = 0.06 * (hi - lo or 1.0)
    y_ticks = nice_ticks(lo - pad, hi + pad)
    y0, y1 = min(y_ticks[0], lo - pad), max(y_ticks[-1], hi + pad)
    x_ticks = nice_ticks(0, last)

    def px(iteration: float) -> float:
        return left + (width - left - right) * iteration / last

    def py(v: float) -> float:
        return top + (height - top - bottom) * (y1 - v) / (y1 - y0)

    parts = [f'<svg class="theta-plot" viewBox="0 0 {width:.0f} {height:.0f}" width="{width:.0f}" '
             f'height="{height:.0f}" role="img" aria-label="theta against iteration">']
    for v in y_ticks:
        parts.append(f'<line class="grid" x1="{left}" x2="{width - right}" y1="{py(v):.1f}" y2="{py(v):.1f}"/>'
                     f'<text class="tick" x="{left - 8}" y="{py(v) + 4:.1f}" text-anchor="end">{v:g}</text>')
    for i in x_ticks:
        parts.append(f'<text class="tick" x="{px(i):.1f}" y="{height - bottom + 18}" text-anchor="middle">{i:g}</text>')
    parts.append(f'<line class="axis" x1="{left}" x2="{width - right}" y1="{height - bottom}" y2="{height - bottom}"/>'
                 f'<line class="axis" x1="{left}" x2="{left}" y1="{top}" y2="{height - bottom}"/>'
                 f'<text class="axis-label" x="{(left + width - right) / 2:.0f}" y="{height - 6}" '
                 f'text-anchor="middle">iteration</text>')
    for k, (col, label) in enumerate(zip(THETA_COLOURS, THETA_LABELS)):
        points = " ".join(f"{px(at[i]):.1f},{py(history[i, k]):.1f}" for i in plotted)
        parts.append(f'<polyline class="theta-line" data-component="{k}" points="{points}" stroke="{col}"/>')
        ly = top + 14 + 22 * k
        parts.append(f'<line x1="{width - right + 14}" x2="{width - right + 38}" y1="{ly}" y2="{ly}" '
                     f'stroke="{col}" stroke-width="3"/><text class="legend" x="{width - right + 44}" '
                     f'y="{ly + 4}">{escape(label)}</text>')
    parts.append("</svg>")
    return "".join(parts)
