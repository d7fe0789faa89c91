"""A router, a robot service with several real TendrilScenes, and a learner's session, in this process.

Each test session takes its own free TCP ports on 127.0.0.1, so parallel runs
do not meet. The SAPIEN renderer's set-up (seconds) is paid once per session.
"""

import socket
import sys

import pytest

from tendril.files import load_scenario
from tendril.link import favour_latency
from tendril.robot_client import RobotClient
from tendril.wire import LINK_PROFILES
from tendril.zenoh_config import open_session

ROBOTS = ("alpha", "beta")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session", name="free_port")
def free_port_fixture():
    """free_port() for test modules, which cannot import this conftest."""
    return free_port


@pytest.fixture(scope="session")
def router_endpoint():
    previous = favour_latency()  # as `tendril sim` does; robot and learner share this process here
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session("router", listen=[endpoint])
    yield endpoint
    router.close()
    sys.setswitchinterval(previous)


@pytest.fixture(scope="session")
def sim_host(router_endpoint):
    from tendril.robot_sim.service import SimHost

    session = open_session("client", connect=[router_endpoint])
    host = SimHost(session, load_scenario("planar"), ROBOTS, LINK_PROFILES["none"], seed=7)
    yield host
    host.close()
    session.close()


@pytest.fixture(scope="session")
def learner_session(router_endpoint, sim_host):
    session = open_session("client", connect=[router_endpoint])
    yield session
    session.close()


@pytest.fixture(autouse=True)
def perfect_links_again(request):
    """Tests may change a robot's link; the next test starts from `none` again."""
    yield
    if "sim_host" in request.fixturenames:
        for service in request.getfixturevalue("sim_host").robots.values():
            service.set_link(LINK_PROFILES["none"])


@pytest.fixture()
def client(learner_session):
    """A RobotClient factory; every client is closed after the test."""
    made = []

    def make(robot: str = ROBOTS[0], **options) -> RobotClient:
        made.append(RobotClient(learner_session, robot, **options))
        return made[-1]

    yield make
    for c in made:
        c.close()
