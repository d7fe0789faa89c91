"""Every `tendril ...` command the README and docs/ show exists, with the flags they show.

The commands are taken from code blocks and backtick spans; each is checked against its own
`--help` (cheap, and what drifts first), and the offline experiment the README times is run.
"""

import functools
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
GROUPS = {"experiment", "health", "certs"}  # commands whose first argument is a subcommand
SPAN = re.compile(r"```[a-z]*\n(.*?)```|`([^`\n]+)`", re.S)
COMMAND = re.compile(r"(?:^|[\s/])tendril ((?:[a-z][\w|-]*)(?: [a-z][\w|-]*)?)((?: [^\n`#|;]*)?)")


def shown_commands() -> list[tuple[str, str, tuple[str, ...]]]:
    found = set()
    for doc in DOCS:
        for block, span in SPAN.findall(doc.read_text()):
            for text in (block or span).splitlines():
                for words, rest in COMMAND.findall(text):
                    head = words.split()
                    name = head[0]
                    for command in name.split("|"):
                        subs = head[1].split("|") if command in GROUPS and len(head) > 1 else [""]
                        flags = tuple(sorted({f.split("=")[0] for f in re.findall(r"(?<![\w-])--[a-z][\w-]*", rest)}))
                        for sub in subs:
                            found.add((doc.name, f"{command} {sub}".strip(), flags))
    return sorted(found)


@functools.cache
def help_of(path: str) -> tuple[int, str]:
    done = subprocess.run([sys.executable, "-m", "tendril", *path.split(), "--help"], capture_output=True,
                          text=True, timeout=120, env={**os.environ, "COLUMNS": "250"})
    return done.returncode, done.stdout + done.stderr


COMMANDS = shown_commands()


def test_the_docs_show_commands_at_all():
    assert len(COMMANDS) > 30 and {c for _, c, _ in COMMANDS} >= {"up", "sim", "train", "experiment planar"}


@pytest.mark.parametrize("doc, command, flags", COMMANDS, ids=[f"{d}:{c}" for d, c, _ in COMMANDS])
def test_a_shown_command_exists_with_its_flags(doc, command, flags):
    code, text = help_of(command)
    assert code == 0, f"{doc} shows `tendril {command}`, which does not exist:\n{text[-500:]}"
    missing = [f for f in flags if f not in text]
    assert not missing, f"{doc} shows `tendril {command}` with {missing}, which it does not take"


def test_the_offline_experiment_the_readme_times_runs(tmp_path):
    done = subprocess.run([sys.executable, "-m", "tendril", "experiment", "planar", "--features",
                           str(REPO / "scenarios" / "features" / "planar-paper.json"), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "table.json").exists() and (tmp_path / "theta.json").exists()
