"""`tendril up` runs a secure plane: mTLS and access control, each role held to what it may do.

One `tendril up` serves for the whole module; every test connects to its
router as one identity of DATA/pki (or none) and tries what that identity
must not do, beside what it may.
"""

import contextlib
import json
import threading
import time
import uuid

import pytest

from tendril.errors import InputError
from tendril.link import LinkChange
from tendril.processes import ProcessGroup, free_port, tendril_command
from tendril.robot_client import NoReply, RobotClient
from tendril.secure_plane import OBSERVER_ID, OPERATOR_ID, SecurePlane
from tendril.wire import Command, ReplyMeta, robot_keys
from tendril.zenoh_config import open_session

ROBOTS = ("tendril-1", "tendril-2")
QUIET_S = 0.5  # how long a denied message has to show up after an allowed one behind it did


@pytest.fixture(scope="module")
def up(tmp_path_factory):
    data = tmp_path_factory.mktemp("up")
    router_port, api_port = free_port(), free_port()
    with ProcessGroup() as group:
        child = group.start("up", tendril_command("up", "--data", str(data), "--router-port", str(router_port),
                                                  "--port", str(api_port), "--iterations", "20",
                                                  "--executions", "2"),
                            ready="serving; press Ctrl-C", timeout_s=300)
        plane = SecurePlane(data / "pki", f"tls/127.0.0.1:{router_port}", ROBOTS, "learner-1")
        yield plane, child


def session_as(plane, role, name):
    return open_session("client", config_file=plane.config(role, name), connect_timeout_s=5)


@contextlib.contextmanager
def sessions_as(plane, *identities):
    """One session per (role, name), all closed at the end."""
    sessions = [session_as(plane, role, name) for role, name in identities]
    try:
        yield sessions
    finally:
        for session in sessions:
            session.close()


class Inbox:
    """Samples of one key expression, as they arrive."""

    def __init__(self, session, key):
        self.samples, self.event = [], threading.Event()
        self.subscriber = session.declare_subscriber(key, self._take)

    def _take(self, sample):
        self.samples.append(sample)
        self.event.set()

    def wait(self, count=1, timeout_s=5.0):
        deadline = time.monotonic() + timeout_s
        while len(self.samples) < count and time.monotonic() < deadline:
            time.sleep(0.02)
        return len(self.samples) >= count


def test_the_plane_is_tls_with_mutual_authentication(up):
    plane, child = up
    assert plane.endpoint.startswith("tls/")
    assert any("secure plane: mTLS and access control" in line for line in child.lines)
    config = json.loads(plane.config("router", "router").read_text())
    assert config["transport"]["link"]["tls"]["enable_mtls"] is True
    assert config["access_control"]["default_permission"] == "deny"
    for key in plane.folder.rglob("*.key"):
        assert key.stat().st_mode & 0o777 == 0o600, key


def test_a_client_without_a_certificate_cannot_connect(up, tmp_path):
    plane, _ = up
    with pytest.raises(InputError, match="cannot connect"):
        open_session("client", connect=[plane.endpoint.replace("tls/", "tcp/")], connect_timeout_s=2)
    no_cert = tmp_path / "no-cert.json5"
    no_cert.write_text(json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": str(plane.ca / "ca.crt")}}}}))
    with pytest.raises(InputError, match="cannot connect"):
        open_session("client", connect=[plane.endpoint], config_file=no_cert, connect_timeout_s=2)


def test_a_certificate_from_another_ca_is_refused(up, tmp_path):
    plane, _ = up
    stranger = SecurePlane(tmp_path / "pki", plane.endpoint, ROBOTS, "learner-1")
    stranger.prepare()  # the same names, another CA
    with pytest.raises(InputError, match="cannot connect"):
        session_as(stranger, "operator", OPERATOR_ID)


def test_an_observer_sees_camera_images_but_cannot_command(up):
    plane, _ = up
    with sessions_as(plane, ("operator", OPERATOR_ID), ("observer", OBSERVER_ID)) as (operator, observer):
        camera = Inbox(observer, robot_keys("tendril-1").camera)
        with RobotClient(operator, "tendril-1") as robot:
            before = robot.goto(3).meta.state
            assert camera.wait(1, timeout_s=10), "the observer saw no camera image"
            assert camera.samples[-1].payload.to_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            # the observer's own command: a goto to another state, put straight on the command key
            observer.put(robot_keys("tendril-1").cmd, Command(run=uuid.uuid4().hex, seq=0, op="goto",
                                                               state=12).to_json())
            time.sleep(QUIET_S)
            assert robot.info().state == before == 3, "the observer moved the robot"
            with RobotClient(observer, "tendril-1", attempts=1, retransmit_s=1.0) as theirs, \
                    pytest.raises(NoReply):
                theirs.step(5)


def test_robot_one_cannot_speak_for_robot_two(up):
    plane, _ = up
    with sessions_as(plane, ("robot", "tendril-1"), ("observer", OBSERVER_ID)) as (robot_one, observer):
        forged, own = Inbox(observer, robot_keys("tendril-2").camera), Inbox(observer, robot_keys("tendril-1").camera)
        meta = ReplyMeta(run="forged", seq=0, state=11, valid=True, reason=None, stamp=time.time())
        deadline = time.monotonic() + 10
        while not own.samples:  # until the router routes the observer's fresh subscriptions
            assert time.monotonic() < deadline, "robot tendril-1 could not publish its own camera"
            robot_one.put(robot_keys("tendril-1").camera, b"\x89PNG own", attachment=meta.to_json())
            own.wait(1, timeout_s=0.2)
        robot_one.put(robot_keys("tendril-2").camera, b"\x89PNG all goal", attachment=meta.to_json())
        robot_one.put(robot_keys("tendril-1").camera, b"\x89PNG after", attachment=meta.to_json())
        deadline = time.monotonic() + 5
        while b"\x89PNG after" not in [x.payload.to_bytes() for x in own.samples]:
            assert time.monotonic() < deadline, "the marker behind the forged picture never came"
            time.sleep(0.02)
        time.sleep(QUIET_S)
        assert forged.samples == [], "robot tendril-1 published as tendril-2"


def test_a_learner_cannot_change_a_link_but_an_operator_can(up):
    plane, _ = up
    with sessions_as(plane, ("learner", "learner-1"), ("operator", OPERATOR_ID)) as (learner, operator):
        keys = robot_keys("tendril-2")
        learner.put(keys.link, LinkChange(loss=1.0).to_json())
        replies = list(learner.get(keys.link, payload=LinkChange(delay_ms=600_000).to_json(), timeout=1.0))
        assert not any(r.ok is not None for r in replies)
        time.sleep(QUIET_S)
        with RobotClient(operator, "tendril-2") as robot:
            link = robot.info().link
            assert (link.loss, link.delay_ms) == (0.0, 0.0), "the learner changed the link"
            assert robot.link(LinkChange(jitter_ms=0.5)).jitter_ms == 0.5  # the legitimate path
            assert robot.link(LinkChange(profile="none")).jitter_ms == 0.0
        # and the learner still commands robots, its own job
        with RobotClient(learner, "tendril-2") as robot:
            assert robot.goto(7).meta.state == 7
