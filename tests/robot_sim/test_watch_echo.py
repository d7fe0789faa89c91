"""`tendril echo` and `tendril watch` against a real router and a real `tendril sim`, driven by a RobotClient.

One router and one robot serve the module (a robot's renderer takes most of a minute to start);
each test runs `tendril echo` or `tendril watch` as its own process, as a user would.
"""

import json
import time
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from tendril.processes import ProcessGroup, start_router, start_sim
from tendril.robot_client import RobotClient
from tendril.zenoh_config import open_session

from tests.helpers.tendril_process import tendril_factory

ROBOT = "w1"
WIDE = {"COLUMNS": "400"}  # so that rich does not wrap a one-line error


@pytest.fixture(scope="module")
def endpoint(free_port):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ProcessGroup() as group:
        start_router(group, endpoint)
        start_sim(group, endpoint, [ROBOT], timeout_s=240)
        yield endpoint


@pytest.fixture(scope="module")
def session(endpoint):
    opened = open_session("client", connect=[endpoint])
    yield opened
    opened.close()


@pytest.fixture()
def robot(session):
    with RobotClient(session, ROBOT, retransmit_s=0.5, attempts=20) as client:
        yield client


@pytest.fixture()
def tendril():
    yield from tendril_factory()


def drive_until_done(robot, *children, timeout_s=30.0):
    """Commands (goto and step, so the robot moves) until every child has exited."""
    deadline = time.monotonic() + timeout_s
    while any(c.popen.poll() is None for c in children) and time.monotonic() < deadline:
        robot.goto(7)
        robot.step(5)
    for child in children:
        assert child.popen.wait(timeout=10) == 0, child.stderr


def test_echo_prints_decoded_replies_and_camera_summaries_and_stops_at_its_count(endpoint, robot, tendril):
    text = tendril("echo", f"tendril/{ROBOT}/*", "--count", "6", "--connect", endpoint)
    as_json = tendril("echo", f"tendril/{ROBOT}/*", "--count", "6", "--json", "--connect", endpoint)
    for child in (text, as_json):
        child.wait_for("listening", where="stderr")
    drive_until_done(robot, text, as_json)

    assert len(text.stdout) == len(as_json.stdout) == 6  # --count, though the robot was driven on
    records = [json.loads(line) for line in as_json.stdout]
    assert {r["kind"] for r in records} <= {"command", "camera", "reply"}
    camera = next(r for r in records if r["kind"] == "camera")
    assert camera["key"] == f"tendril/{ROBOT}/camera" and camera["size"] > 0
    assert camera["message"]["png"] == {"width": 64, "height": 64, "bit_depth": 8, "colours": "rgb"}
    assert camera["message"]["state"] in (7, 8) and camera["message"]["valid"] is True
    reply = next(r for r in records if r["kind"] == "reply")
    assert set(reply["message"]) == {"run", "seq", "state", "valid", "reason", "stamp"}
    assert all(isinstance(r["time"], float) for r in records)

    camera_line = next(line for line in text.stdout if f"tendril/{ROBOT}/camera camera " in line)
    assert "png 64x64 rgb8" in camera_line and "valid=true" in camera_line and "\\x89PNG" not in camera_line
    assert any(f"tendril/{ROBOT}/state reply " in line and "state=" in line for line in text.stdout)


def test_echo_says_why_a_bad_message_is_bad_escapes_it_and_goes_on(endpoint, session, robot, tendril):
    echo = tendril("echo", f"tendril/{ROBOT}/*", "--connect", endpoint)
    echo.wait_for("listening", where="stderr")
    echo.wait_for("reply", while_waiting=lambda: robot.goto(7))  # the robot's publishers know of echo now
    garbage = b"\x1b[2J\x1b[31mnot json"
    session.put(f"tendril/{ROBOT}/state", garbage)
    session.put(f"tendril/{ROBOT}/camera", b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\xff\xff\xff\xff\xff\xff\xff\xff\x08\x02")
    session.put(f"tendril/{ROBOT}/cmd", b'{"run": "\\u001b]0;owned\\u0007", "seq": 1, "op": "goto", "state": 99}')
    echo.wait_for("op=goto state=99")  # the last of the three, in order
    seen = len(echo.stdout)
    deadline = time.monotonic() + 20
    while not any("reply" in line for line in echo.stdout[seen:]) and time.monotonic() < deadline:
        robot.step(4)  # a stay: echo must go on printing after the bad messages
    assert any("reply" in line for line in echo.stdout[seen:]), echo.stdout
    assert echo.interrupt() == 0  # Ctrl-C ends it cleanly
    lines = echo.stdout
    state = next(line for line in lines if f"tendril/{ROBOT}/state bad" in line)
    assert f"{len(garbage)}B" in state and "Expecting value" in state and "\\x1b[2J" in state
    camera = next(line for line in lines if f"tendril/{ROBOT}/camera bad" in line)
    assert "camera metadata" in camera  # the header is read, and the missing metadata named
    command = next(line for line in lines if f"tendril/{ROBOT}/cmd command" in line and "state=99" in line)
    assert "run=\\x1b]0;owned\\x07" in command  # decoded, and its terminal escape shown, not obeyed
    assert not any("\x1b" in line or "\x07" in line for line in lines)
    assert len(lines) > seen and "Traceback" not in "\n".join(echo.stderr)


@pytest.mark.parametrize("key, says", [("other/robot/state", "is outside tendril/**"),
                                       ("**", "is outside tendril/**"),
                                       ("tendril//state", "is not a key expression")])
def test_echo_refuses_a_key_outside_tendril_in_one_line(tendril, key, says):
    echo = tendril("echo", key, "--connect", "tcp/127.0.0.1:9", env=WIDE)  # refused before any connection
    assert echo.popen.wait(timeout=60) == 2
    time.sleep(0.2)
    assert len(echo.stderr) == 1 and says in echo.stderr[0], echo.stderr
    assert echo.stdout == []


def frame(url):
    with urllib.request.urlopen(url + "frame.png", timeout=5) as answer:
        assert answer.headers["Content-Type"] == "image/png"
        return answer.read()


def picture_or_none(url):
    try:
        return frame(url)
    except urllib.error.HTTPError as exc:
        assert exc.code == 404  # no picture yet
        return None


def test_watch_serves_the_latest_picture_and_it_changes_when_the_robot_moves(endpoint, robot, tendril, free_port):
    watch = tendril("watch", "--robot", ROBOT, "--port", str(free_port()), "--every", "0.5", "--connect", endpoint)
    url = watch.wait_for("camera: http://127.0.0.1:").split("camera: ")[1]
    with urllib.request.urlopen(url, timeout=5) as answer:
        page = answer.read().decode()
    assert "<img" in page and "setInterval(refresh, 1000)" in page and "https://" not in page  # no CDN

    deadline = time.monotonic() + 30
    while (before := picture_or_none(url)) is None and time.monotonic() < deadline:
        robot.goto(7)  # until the robot's camera publisher knows of watch's subscriber
        time.sleep(0.2)
    assert before is not None, "watch never served a picture"
    robot.goto(7)
    time.sleep(0.5)
    before = frame(url)
    robot.step(5)  # right: S8 to S9
    deadline = time.monotonic() + 10
    while (after := frame(url)) == before and time.monotonic() < deadline:
        time.sleep(0.1)
    assert after != before, "the picture did not change after the robot moved"
    picture = cv2.imdecode(np.frombuffer(after, np.uint8), cv2.IMREAD_COLOR)
    assert picture.shape == (64, 64, 3)
    with urllib.request.urlopen(url + "state.json", timeout=5) as answer:
        assert "state S9 (index 8), valid" in json.loads(answer.read())["caption"]

    line = watch.wait_for("last command step seq")
    assert "last move valid" in line and "reply time last" in line and "link none" in line
    assert watch.interrupt() == 0
    assert "Traceback" not in "\n".join(watch.stderr)


def test_watch_on_a_robot_nobody_serves_exits_3_in_one_line(endpoint, tendril):
    watch = tendril("watch", "--robot", "nobody-here", "--timeout", "1", "--connect", endpoint, env=WIDE)
    assert watch.popen.wait(timeout=60) == 3
    time.sleep(0.2)
    assert len(watch.stderr) == 1 and "robot 'nobody-here' does not answer" in watch.stderr[0], watch.stderr
