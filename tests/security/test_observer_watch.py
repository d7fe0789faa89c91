"""An observer watches a robot on the secure plane with `tendril watch` and `tendril echo`, and commands nothing.

The plane of `tendril up` (DATA/pki: a CA, one certificate per process), with a router and one
robot started by hand under their own certificates; the operator drives the robot, the observer's
config file is the one `tendril up` writes (DATA/pki/observer/zenoh.json5).
"""

import json
import time
import urllib.request
import uuid

import pytest

from tendril.processes import ProcessGroup, free_port, start_router, start_sim
from tendril.robot_client import RobotClient
from tendril.secure_plane import OBSERVER_ID, OPERATOR_ID, ROUTER_ID, secure_plane
from tendril.wire import Command, robot_keys
from tendril.zenoh_config import open_session

from tests.helpers.tendril_process import tendril_factory

ROBOT = "tendril-1"


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    plane = secure_plane(tmp_path_factory.mktemp("up"), free_port(), (ROBOT,), "learner-1")
    with ProcessGroup() as group:
        start_router(group, plane.endpoint, zenoh_config=plane.config("router", ROUTER_ID))
        start_sim(group, plane.endpoint, [ROBOT], timeout_s=240, zenoh_config=plane.config("robot", ROBOT))
        yield plane


@pytest.fixture(scope="module")
def operator(plane):
    session = open_session("client", config_file=plane.config("operator", OPERATOR_ID), connect_timeout_s=5)
    with RobotClient(session, ROBOT, retransmit_s=0.5, attempts=20) as robot:
        yield robot
    session.close()


@pytest.fixture()
def tendril():
    yield from tendril_factory()


def test_an_observer_watches_a_robot_and_its_command_moves_nothing(plane, operator, tendril):
    observer = str(plane.config("observer", OBSERVER_ID))
    watch = tendril("watch", "--robot", ROBOT, "--port", str(free_port()), "--every", "0.5",
                    "--zenoh-config", observer)
    url = watch.wait_for("camera: http://").split("camera: ")[1]
    line = watch.wait_for("state S", while_waiting=lambda: operator.goto(3))
    # the router does not let an observer read commands, and watch says so rather than showing nothing
    assert "last command not visible: observer:observer may subscribe to tendril/*/camera" in line
    line = watch.wait_for("(picture ", while_waiting=lambda: operator.goto(3))
    assert "state S4 (index 3)" in line and "last move valid" in line
    with urllib.request.urlopen(url + "frame.png", timeout=5) as answer:
        assert answer.read()[:8] == b"\x89PNG\r\n\x1a\n"

    session = open_session("client", config_file=observer, connect_timeout_s=5)
    try:  # the observer's own goto, put straight on the command key, is refused by the router
        session.put(robot_keys(ROBOT).cmd, Command(run=uuid.uuid4().hex, seq=0, op="goto", state=12).to_json())
        time.sleep(0.5)
        assert operator.info().state == 3, "the observer moved the robot"
    finally:
        session.close()
    assert watch.interrupt() == 0


def test_an_observer_echoes_what_it_may_read_and_is_told_what_it_may_not(plane, operator, tendril):
    observer = str(plane.config("observer", OBSERVER_ID))
    wide = tendril("echo", "tendril/**", "--zenoh-config", observer, env={"COLUMNS": "400"})
    wide.wait_for("warning: observer:observer may subscribe to", where="stderr")
    echo = tendril("echo", "tendril/*/state", "--json", "--count", "2", "--zenoh-config", observer)
    echo.wait_for("listening", where="stderr")
    deadline = time.monotonic() + 30
    while echo.popen.poll() is None and time.monotonic() < deadline:
        operator.goto(5)
    assert echo.popen.wait(timeout=10) == 0, echo.stderr
    records = [json.loads(line) for line in echo.stdout]
    assert [r["kind"] for r in records] == ["reply", "reply"]
    assert {r["key"] for r in records} == {f"tendril/{ROBOT}/state"} and records[-1]["message"]["state"] == 5
    assert wide.stdout == []  # refused as a whole by the router: echo warned, and nothing came
    assert wide.interrupt() == 0
