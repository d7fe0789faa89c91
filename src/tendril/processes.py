"""Starting Tendril's services as separate OS processes, and stopping them cleanly.

Used by the commands that bring up the pipeline themselves (`tendril
experiment` without --connect, `tendril up`) and by the tests. A child is
ready when it prints its ready line; every child is stopped with SIGTERM,
then SIGKILL, in reverse order of start, so nothing outlives its parent.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path

from .errors import InputError


class Interrupted(BaseException):
    """SIGINT or SIGTERM, raised in the main thread so that every with-block unwinds and stops its children.

    Not a KeyboardInterrupt, which typer turns into a silent exit 130 whatever
    the signal, and not an Exception, which a retry loop might swallow."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_stopping: list[int] = []  # the signal being handled, once one came


def install_stop_signals() -> None:
    """SIGINT and SIGTERM both raise Interrupted, once: a later one while stopping is only noted.

    Python's default SIGTERM ends the process at once, so the children a command
    started (in their own sessions, which a terminal's Ctrl-C does not reach)
    would live on. A second signal must not break off the stopping either.
    Commands that serve until a signal install their own handlers over these.
    """
    def on_signal(signum: int, _frame: object) -> None:
        if _stopping:
            print(f"{signal.Signals(signum).name} again: still stopping", file=sys.stderr, flush=True)
            return
        _stopping.append(signum)
        raise Interrupted(signum)

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, on_signal)


def wait_for_stop_signal() -> None:
    """Block until SIGINT or SIGTERM; either ends a service command cleanly."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    stop.wait()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_in_use(port: int) -> bool:
    """Something on this host already listens on ``port``."""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def tendril_command(*args: str, zenoh_config: Path | None = None) -> list[str]:
    """The argv that runs `tendril ARGS` with this interpreter (and ``--zenoh-config`` when given)."""
    config = ["--zenoh-config", str(zenoh_config)] if zenoh_config is not None else []
    return [sys.executable, "-m", "tendril", *args, *config]


class Child:
    def __init__(self, name: str, argv: Sequence[str], env: dict[str, str] | None, log_path: Path | None):
        self.name, self.argv = name, list(argv)
        self.lines: deque[str] = deque(maxlen=200)
        self._log = open(log_path, "a") if log_path else None  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     errors="replace", env={**os.environ, **(env or {})}, start_new_session=True, bufsize=1)
        self._reader = threading.Thread(target=self._read, name=f"read-{name}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if self._log:
                self._log.write(line)
                self._log.flush()

    def wait_for(self, text: str, timeout_s: float, count: int = 1) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if sum(text in line for line in list(self.lines)) >= count:
                return
            self.check()
            time.sleep(0.05)
        raise TimeoutError(f"{self.name} did not print {text!r} within {timeout_s} s:\n" + "\n".join(self.lines))

    def check(self) -> None:
        """RuntimeError with the exit code and the last lines printed, if the child has exited."""
        if self.proc.poll() is not None:
            self._reader.join(1.0)
            raise RuntimeError(f"{self.name} exited with code {self.proc.returncode}:\n" + "\n".join(self.lines))

    def kill(self) -> None:
        """SIGKILL, as a crash would."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
            except ProcessLookupError:
                pass
        self._reader.join(2.0)
        if self._log:
            self._log.close()
            self._log = None
        return self.proc.returncode


class ProcessGroup:
    """Children started in order, stopped in reverse order; a context manager."""

    def __init__(self, log_dir: Path | None = None):
        self.children: list[Child] = []
        self.log_dir = log_dir
        if log_dir:
            log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, argv: Sequence[str], ready: str | None = None, ready_count: int = 1,
              timeout_s: float = 60.0, env: dict[str, str] | None = None) -> Child:
        child = Child(name, argv, env, self.log_dir / f"{name}.log" if self.log_dir else None)
        self.children.append(child)
        if ready:
            child.wait_for(ready, timeout_s, ready_count)
        return child

    def check(self) -> None:
        """RuntimeError naming the first child that has exited, if any has."""
        for child in self.children:
            child.check()

    def stop(self) -> None:
        for child in reversed(self.children):
            child.stop()
        self.children.clear()

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()


def start_router(group: ProcessGroup, endpoint: str, env: dict[str, str] | None = None,
                 zenoh_config: Path | None = None) -> Child:
    return group.start("router", tendril_command("router", "--listen", endpoint, zenoh_config=zenoh_config),
                       ready="ready", timeout_s=30, env=env)


SIM_READY = "tendril sim ready"


def start_sim(group: ProcessGroup, endpoint: str, robots: Sequence[str], scenario: str = "planar",
              link_args: Sequence[str] = (), name: str = "sim", timeout_s: float = 120.0,
              env: dict[str, str] | None = None, wait: bool = True, zenoh_config: Path | None = None) -> Child:
    """A robot service for ``robots``; ``wait=False`` returns at once (then ``child.wait_for(SIM_READY, ...)``)."""
    if not robots:
        raise InputError("start_sim needs at least one robot id")
    robot_args = [arg for robot in robots for arg in ("--robot", robot)]
    argv = tendril_command("sim", "--connect", endpoint, "--scenario", scenario, *link_args, *robot_args,
                           zenoh_config=zenoh_config)
    return group.start(name, argv, ready=SIM_READY if wait else None, ready_count=len(robots), timeout_s=timeout_s,
                       env=env)


def start_api(group: ProcessGroup, endpoint: str, port: int, env: dict[str, str] | None = None,
              zenoh_config: Path | None = None, name: str = "api") -> Child:
    """The gateway on ``port``, taking runs to learners through ``endpoint``; returns at once
    (wait for its GET /health: tendril.gateway_client.GatewayClient.wait_healthy)."""
    return group.start(name, tendril_command("api", "--port", str(port), "--connect", endpoint,
                                             zenoh_config=zenoh_config), env=env)


LEARNER_READY = "tendril learner ready"


def start_learner(group: ProcessGroup, endpoint: str, runs_dir: Path, api_url: str | None = None,
                  env: dict[str, str] | None = None, zenoh_config: Path | None = None, name: str = "learner",
                  timeout_s: float = 60.0) -> Child:
    """A learner keeping its runs in ``runs_dir`` and uploading its policies to ``api_url`` (if any); ready when
    it takes jobs."""
    api = ["--api-url", api_url] if api_url else []
    return group.start(name, tendril_command("learner", "--connect", endpoint, "--runs-dir", str(runs_dir), *api,
                                             zenoh_config=zenoh_config), ready=LEARNER_READY, timeout_s=timeout_s,
                       env=env)
