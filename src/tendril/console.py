"""The terminal's progress display, one look for every long command.

In a terminal: a bar that fits 80 columns (the description is shortened, never
the numbers) with the time spent and an estimate of the time left. Elsewhere (a
log file, CI): a plain line now and then, since a bar redrawn in place prints
nothing readable there.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Column

PLAIN_EVERY_S = 10.0


def progress_bar(console: Console) -> Progress | PlainProgress:
    if not console.is_terminal:
        return PlainProgress(console)
    fixed = Column(no_wrap=True)  # numbers are never shortened; the description is, with an ellipsis
    return Progress(TextColumn("{task.description}", table_column=Column(max_width=26, no_wrap=True,
                                                                         overflow="ellipsis")),
                    BarColumn(bar_width=14), MofNCompleteColumn(table_column=fixed), TimeElapsedColumn(fixed),
                    TextColumn("eta"), TimeRemainingColumn(table_column=fixed), console=console, transient=False)


@dataclass
class _Task:
    description: str
    total: float | None
    completed: float = 0.0
    started: float = field(default_factory=time.monotonic)
    said: float = 0.0
    last_said: float | None = None


class PlainProgress:
    """Progress's add_task/update as plain lines: one at the start, one every ``every_s``, one at the end."""

    def __init__(self, console: Console, every_s: float = PLAIN_EVERY_S, clock=time.monotonic):
        self.console, self.every_s, self.clock = console, every_s, clock
        self.tasks: list[_Task] = []
        self._lock = threading.Lock()  # a remote run reports from one thread per robot

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc) -> None:
        for task in self.tasks:
            if task.completed != task.last_said:
                self._say(task)

    def add_task(self, description: str, total: float | None = None, **_) -> int:
        self.tasks.append(_Task(description, total, started=self.clock()))
        self._say(self.tasks[-1])
        return len(self.tasks) - 1

    def update(self, task_id: int, completed: float | None = None, advance: float | None = None, **_) -> None:
        with self._lock:
            task = self.tasks[task_id]
            if completed is not None:  # threads may report out of order: the count only grows
                task.completed = max(task.completed, completed)
            if advance is not None:
                task.completed += advance
            done = task.total is not None and task.completed >= task.total
            if (done and task.last_said != task.completed) or (not done and self.clock() - task.said >= self.every_s):
                self._say(task)

    def _say(self, task: _Task) -> None:
        now = self.clock()
        elapsed = now - task.started
        line = f"{task.description}: {task.completed:g}"
        if task.total:
            line += f"/{task.total:g} ({100 * task.completed / task.total:.0f} %)"
        line += f", {elapsed:.0f} s"
        if task.total and 0 < task.completed < task.total:
            line += f", about {elapsed * (task.total - task.completed) / task.completed:.0f} s left"
        self.console.print(line, highlight=False, soft_wrap=True)
        task.said, task.last_said = now, task.completed
