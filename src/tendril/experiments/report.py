"""Printing a policy table beside the paper's Table I."""

from __future__ import annotations

import numpy as np
from rich import box
from rich.console import Console
from rich.table import Table

from .table_protocol import mean_absolute_difference, paper_table


def print_beside_paper(percent: np.ndarray, console: Console | None = None) -> float:
    """Print ours / paper per action and state; return the mean absolute difference."""
    console = console or Console()
    paper = paper_table()
    theirs = np.asarray(paper["percent"])
    # One row a state keeps the table within 80 columns.
    table = Table(title="Action probabilities in percent, ours/paper's (Table I)", box=box.SIMPLE_HEAD,
                  pad_edge=False)
    table.add_column("state")
    for action in paper["actions"]:
        table.add_column(action, justify="right")
    for j, state in enumerate(paper["states"]):
        cells = []
        for i in range(len(paper["actions"])):
            cell = f"{percent[i][j]:.1f}/{theirs[i][j]:.1f}"
            cells.append(f"[bold]{cell}[/]" if max(percent[i][j], theirs[i][j]) >= 50 else cell)
        table.add_row(state, *cells)
    console.print(table)
    mad = mean_absolute_difference(percent, theirs)
    console.print(f"mean absolute difference from the paper's table: [bold]{mad:.2f}[/] percentage points")
    return mad
