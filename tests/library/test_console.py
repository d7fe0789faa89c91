"""The progress display: a bar that fits 80 columns with an ETA in a terminal, plain lines elsewhere."""

import io

from rich.console import Console
from rich.text import Text

from tendril.console import PlainProgress, progress_bar


def test_the_bar_fits_80_columns_and_shortens_only_the_description():
    console = Console(width=80, force_terminal=True, file=io.StringIO())
    with progress_bar(console) as bar:
        task = bar.add_task("150 runs on 15 robots over Zenoh through the gateway link", total=225000)
        bar.update(task, completed=120000)
    line = Text.from_ansi(console.file.getvalue().split("\r")[-1]).plain.rstrip()
    assert len(line) <= 80
    assert "120000/225000" in line and "eta" in line and "…" in line


def test_outside_a_terminal_plain_lines_come_now_and_then_with_time_left():
    now = [0.0]
    console = Console(file=io.StringIO(), force_terminal=False, width=200)
    assert isinstance(progress_bar(console), PlainProgress)
    with PlainProgress(console, every_s=10.0, clock=lambda: now[0]) as bar:
        task = bar.add_task("training", total=100)
        for step in range(1, 100):
            now[0] = step * 0.5  # 50 s for the whole work
            bar.update(task, completed=step)
        now[0] = 50.0
        bar.update(task, completed=100)
    lines = console.file.getvalue().splitlines()
    assert lines[0] == "training: 0/100 (0 %), 0 s"
    assert lines[1] == "training: 20/100 (20 %), 10 s, about 40 s left"
    assert lines[-1] == "training: 100/100 (100 %), 50 s"
    assert len(lines) == 6  # the start, at 10, 20, 30 and 40 s, the end: not one line per update


def test_plain_lines_stay_one_per_interval_when_threads_report_at_once():
    """A remote run reports from a thread per robot: one line per interval, and the end said once."""
    import threading
    import time

    class SlowFile(io.StringIO):  # printing takes time, as on a real terminal or pipe
        def write(self, text):
            time.sleep(0.002)
            return super().write(text)

    now = [0.0]
    console = Console(file=SlowFile(), force_terminal=False, width=200)
    with PlainProgress(console, every_s=10.0, clock=lambda: now[0]) as bar:
        task = bar.add_task("training", total=4000)
        now[0] = 11.0

        def report(offset):
            for step in range(offset, 4001, 4):
                bar.update(task, completed=step)

        threads = [threading.Thread(target=report, args=(k,)) for k in range(1, 5)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    lines = console.file.getvalue().splitlines()
    assert len(lines) == 3, lines  # the start, one at 11 s, the end
    assert lines[-1].startswith("training: 4000/4000 (100 %)")
