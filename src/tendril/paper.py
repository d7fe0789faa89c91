"""The paper's published results as data, for every layer: Table I of Frazelle et al.

The experiments compare against it and so does the gateway's web page; the
gateway may not import the experiments (the top floor), so the access lives
here, in the library. The file itself stays in the experiments' package data,
where the wheel and the image's check of it have always found it.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources

import numpy as np

PAPER_TABLE_SCENARIO = "planar"  # the scenario whose Table I the paper published


@cache
def _paper_table_text() -> str:
    return resources.files("tendril.experiments").joinpath("paper_table1.json").read_text()


def paper_table() -> dict:
    """Table I of the paper as data: actions, states, percent (6 x 15), a fresh copy each call."""
    return json.loads(_paper_table_text())


def mean_absolute_difference(percent, other) -> float:
    """The mean over every cell of |percent - other|, in percentage points."""
    return float(np.abs(np.asarray(percent, dtype=float) - np.asarray(other, dtype=float)).mean())


def paper_percent_for(scenario_name: str, actions: list[str], states: list[str]) -> np.ndarray | None:
    """The paper's Table I when a table of this scenario, actions and states is comparable to it, else None.

    Only the paper's own planar scenario is: its variants (moved goal, obstacles) share the lattice
    but not the task, so a difference from the paper would say nothing about them.
    """
    paper = paper_table()
    if scenario_name != PAPER_TABLE_SCENARIO or actions != paper["actions"] or states != paper["states"]:
        return None
    return np.asarray(paper["percent"], dtype=float)
