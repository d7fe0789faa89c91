"""Server-side SVG plots of theta against iteration: one policy's or run's three components, and several
policies' side by side (a panel per component, a line per policy, since the components' scales differ).

The SVG is standalone (it names its namespace), so a page that polls a run can parse it as it arrives
and put it in place of the old one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from html import escape

import numpy as np

from tendril.policy_file import PolicyFile

THETA_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")  # the fourth: the centring feature's, if learnt
THETA_LABELS = ("θ₁  ΔI_avg", "θ₂  ΔS_obj", "θ₃  B (move)", "θ₄  ΔC (centring)")
SERIES_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")  # one per compared policy
MAX_PLOT_POINTS = 800
SVG_NS = "http://www.w3.org/2000/svg"


@dataclass(frozen=True)
class Series:
    """A curve's points: iterations (n,) and mean theta (n, 3)."""

    label: str
    at: np.ndarray
    history: np.ndarray


def theta_rows(history) -> np.ndarray:
    """A theta history as (n, components): 3 components, or 4 with the centring feature."""
    rows = np.asarray(history, dtype=float)
    return rows.reshape(len(rows), -1) if len(rows) else rows.reshape(0, 3)


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / count
    step = 10 ** math.floor(math.log10(raw))
    step *= next(m for m in (1, 2, 2.5, 5, 10) if m * step >= raw)
    first = math.ceil(lo / step) * step
    return [first + i * step for i in range(int((hi - first) / step + 1e-9) + 1)]


def plotted(n: int) -> np.ndarray:
    """The indices drawn of n points: all, or every k-th and the last, at most about MAX_PLOT_POINTS."""
    stride = max(1, math.ceil(n / MAX_PLOT_POINTS))
    return np.unique(np.append(np.arange(0, n, stride), n - 1))


def panel(parts: list[str], box: tuple[float, float, float, float], last: float, values: np.ndarray,
          x_ticks: bool) -> tuple[Callable[[float], float], Callable[[float], float]]:
    """Grid, ticks and axes of one panel (left, top, right, bottom in pixels); its x and y scales."""
    left, top, right, bottom = box
    lo, hi = float(values.min()), float(values.max())
    pad = 0.06 * (hi - lo or 1.0)
    y_ticks = nice_ticks(lo - pad, hi + pad, 5 if bottom - top > 150 else 3)
    y0, y1 = min(y_ticks[0], lo - pad), max(y_ticks[-1], hi + pad)

    def px(iteration: float) -> float:
        return left + (right - left) * iteration / last

    def py(v: float) -> float:
        return top + (bottom - top) * (y1 - v) / (y1 - y0)

    for v in y_ticks:
        parts.append(f'<line class="grid" x1="{left}" x2="{right}" y1="{py(v):.1f}" y2="{py(v):.1f}"/>'
                     f'<text class="tick" x="{left - 8}" y="{py(v) + 4:.1f}" text-anchor="end">{v:g}</text>')
    if x_ticks:
        for i in nice_ticks(0, last):
            parts.append(f'<text class="tick" x="{px(i):.1f}" y="{bottom + 18}" text-anchor="middle">{i:g}</text>')
    parts.append(f'<line class="axis" x1="{left}" x2="{right}" y1="{bottom}" y2="{bottom}"/>'
                 f'<line class="axis" x1="{left}" x2="{left}" y1="{top}" y2="{bottom}"/>')
    return px, py


def polyline(at: np.ndarray, values: np.ndarray, px, py, colour: str, attrs: str) -> str:
    points = " ".join(f"{px(at[i]):.1f},{py(values[i]):.1f}" for i in plotted(len(values)))
    return f'<polyline class="theta-line" {attrs} points="{points}" stroke="{colour}"/>'


def legend(parts: list[str], x: float, top: float, entries: list[tuple[str, str]]) -> None:
    for k, (colour, label) in enumerate(entries):
        ly = top + 14 + 22 * k
        parts.append(f'<line x1="{x + 14}" x2="{x + 38}" y1="{ly}" y2="{ly}" stroke="{colour}" stroke-width="3"/>'
                     f'<text class="legend" x="{x + 44}" y="{ly + 4}">{escape(label)}</text>')


def svg_open(width: float, height: float, label: str) -> str:
    return (f'<svg xmlns="{SVG_NS}" class="theta-plot" viewBox="0 0 {width:.0f} {height:.0f}" width="{width:.0f}" '
            f'height="{height:.0f}" role="img" aria-label="{escape(label)}">')


def theta_figure(at, history, x_label: str = "iteration", empty: str = "No theta history yet.",
                 width: float = 900.0, height: float = 330.0, last: float | None = None) -> str:
    """theta's three components against iteration, one line each, on an axis to ``last`` (default: the last
    point; a run still training gives its total, so its curves grow towards the end)."""
    history = theta_rows(history)
    if len(history) == 0:
        return f'<p class="empty">{escape(empty)}</p>'
    at = np.asarray(at, dtype=float)
    box = (64.0, 16.0, width - 170.0, height - 44.0)
    parts = [svg_open(width, height, "theta against iteration")]
    px, py = panel(parts, box, max(float(at[-1]), last or 0.0, 1.0), history, x_ticks=True)
    parts.append(f'<text class="axis-label" x="{(box[0] + box[2]) / 2:.0f}" y="{height - 6}" '
                 f'text-anchor="middle">{escape(x_label)}</text>')
    shown = history.shape[1]
    for k, colour in enumerate(THETA_COLOURS[:shown]):
        parts.append(polyline(at, history[:, k], px, py, colour, f'data-component="{k}"'))
    legend(parts, box[2], box[1], list(zip(THETA_COLOURS[:shown], THETA_LABELS[:shown])))
    parts.append("</svg>")
    return "".join(parts)


def standalone_theta_figure(at, history, x_label: str, empty: str, last: float | None = None) -> str:
    """theta_figure as an SVG document even without points: a line of text in place of the plot."""
    if len(history):
        return theta_figure(at, history, x_label, last=last)
    return (f'{svg_open(900, 60, "no theta yet")}<text class="legend" x="450" y="34" text-anchor="middle">'
            f'{escape(empty)}</text></svg>')


def theta_plot(policy: PolicyFile) -> str:
    """A policy's theta_history: three lines against iteration."""
    return theta_figure(policy.theta_iterations(), policy.theta_history,
                        empty="The learner kept no theta history for this policy.")


def theta_comparison(series: list[Series], width: float = 900.0, panel_height: float = 150.0) -> str:
    """One panel per theta component, stacked on one iteration axis; in each, one line per series."""
    drawn = [s for s in series if len(s.history)]
    if not drawn:
        return '<p class="empty">None of these policies kept a theta history.</p>'
    gap, top, right = 40.0, 24.0, width - 190.0  # each panel's name sits in the gap above it, clear of its lines
    panels = max(s.history.shape[1] for s in drawn)  # a fourth only when a policy learnt the centring feature
    height = top + panels * panel_height + (panels - 1) * gap + 44.0
    last = max(max(float(s.at[-1]) for s in drawn), 1.0)
    parts = [svg_open(width, height, "theta against iteration, one line per policy")]
    for k, name in enumerate(THETA_LABELS[:panels]):
        y_top = top + k * (panel_height + gap)
        values = np.concatenate([s.history[:, k] for s in drawn if s.history.shape[1] > k])
        px, py = panel(parts, (64.0, y_top, right, y_top + panel_height), last, values, x_ticks=k == panels - 1)
        parts.append(f'<text class="panel-label" x="64" y="{y_top - 8:.0f}">{escape(name)}</text>')
        for j, s in enumerate(series):
            if len(s.history) and s.history.shape[1] > k:
                parts.append(polyline(s.at, s.history[:, k], px, py, SERIES_COLOURS[j % len(SERIES_COLOURS)],
                                      f'data-component="{k}" data-series="{j}"'))
    parts.append(f'<text class="axis-label" x="{(64 + right) / 2:.0f}" y="{height - 6}" '
                 f'text-anchor="middle">iteration</text>')
    legend(parts, right, top, [(SERIES_COLOURS[j % len(SERIES_COLOURS)], s.label) for j, s in enumerate(series)])
    parts.append("</svg>")
    return "".join(parts)


def policy_series(label: str, policy: PolicyFile) -> Series:
    return Series(label, np.asarray(policy.theta_iterations(), dtype=float),
                  theta_rows(policy.theta_history))
