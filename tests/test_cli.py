"""The `tendril` command itself: its version, and help that shows no type beside a flag."""

import subprocess
import sys

from tendril import __version__
from tendril.processes import free_port


def tendril(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tendril", *args], capture_output=True, text=True, timeout=120)


def test_version():
    done = tendril("--version")
    assert done.returncode == 0 and done.stdout.strip() == f"tendril {__version__}"


def test_flags_show_no_type_and_options_keep_theirs():
    for args in ((), ("up",), ("train",), ("experiment", "planar")):
        shown = tendril(*args, "--help").stdout
        assert "<bool>" not in shown, args
    assert "<int" in tendril("up", "--help").stdout  # --iterations still says it takes a number


def test_health_takes_its_router_and_port_as_flags():
    dead = free_port()
    done = tendril("health", "api", "--port", str(dead), "--timeout", "1")
    assert done.returncode == 1 and f"no gateway on port {dead}" in done.stderr
    done = tendril("health", "sim", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "1")
    assert done.returncode == 3 and "Traceback" not in done.stderr
    assert "cannot connect" in " ".join(done.stderr.split())
