"""`tendril ARGS` as a child process whose output a test reads as it comes (echo, watch)."""

import os
import queue
import signal
import subprocess
import sys
import threading
import time

import pytest


class Tendril:
    """`tendril ARGS` as a child process; its stdout and stderr lines collected as they come."""

    def __init__(self, *args: str, env: dict | None = None):
        self.popen = subprocess.Popen([sys.executable, "-m", "tendril", *args], stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})
        self.out: queue.Queue[str] = queue.Queue()
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        for stream, into in ((self.popen.stdout, self.stdout), (self.popen.stderr, self.stderr)):
            threading.Thread(target=self._read, args=(stream, into), daemon=True).start()

    def _read(self, stream, into):
        for line in stream:
            into.append(line.rstrip("\n"))

    def wait_for(self, text: str, where: str = "stdout", timeout_s: float = 30.0, while_waiting=None) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = [line for line in getattr(self, where) if text in line]
            if found:
                return found[0]
            if self.popen.poll() is not None and not found:
                time.sleep(0.2)  # the readers may still be behind
                if not any(text in line for line in getattr(self, where)):
                    pytest.fail(f"exited {self.popen.returncode} before {text!r}: {self.stdout} {self.stderr}")
            if while_waiting:
                while_waiting()
            time.sleep(0.1)
        pytest.fail(f"no {text!r} on {where} in {timeout_s} s: {self.stdout[-5:]} {self.stderr[-5:]}")

    def interrupt(self) -> int:
        self.popen.send_signal(signal.SIGINT)
        return self.popen.wait(timeout=15)

    def close(self):
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait()


def tendril_factory():
    """A fixture body: ``start(*args, env=...)`` runs `tendril ARGS`; every child is killed after the test."""
    started = []

    def start(*args, **how):
        started.append(Tendril(*args, **how))
        return started[-1]

    yield start
    for child in started:
        child.close()
