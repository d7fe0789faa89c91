"""Scenes built once per test session: a SAPIEN renderer's first picture costs seconds.

While one scene is alive, later scenes start fast (the render pipeline stays
set up), so ``planar_scene`` is session-scoped and ``make_scene`` builds
short-lived variants of a scenario beside it.

The service tests add a router, a robot service with several real scenes, and a
learner's session, in this process; each test session takes its own free TCP
ports on 127.0.0.1, so parallel runs do not meet.
"""

import sys

import numpy as np
import pytest

from tendril.core.features import image_features
from tendril.files import load_scenario
from tendril.link import LINK_PROFILES, favour_latency
from tendril.processes import free_port
from tendril.robot_client import RobotClient
from tendril.robot_sim.scene import TendrilScene
from tendril.zenoh_config import open_session

ROBOTS = ("alpha", "beta")


@pytest.fixture(scope="session")
def planar_scene():
    with TendrilScene(load_scenario("planar")) as scene:
        scene.render()  # pays the pipeline set-up once, for every scene of the session
        yield scene


@pytest.fixture(scope="session")
def planar_features(planar_scene):
    """(I_avg, S_obj) per planar state, from the real renderer."""
    features = []
    for state in range(planar_scene.lattice.n_states):
        planar_scene.set_state(state)
        features.append(image_features(planar_scene.render(), planar_scene.scenario.segmentation))
    planar_scene.set_state(7)
    return np.array(features)


@pytest.fixture
def make_scene(planar_scene):
    """``make_scene(name, **updates)``: a fresh scene of a scenario with top-level fields replaced."""
    built = []

    def make(name="planar", cache_images=True, **updates):
        scenario = load_scenario(name)
        data = scenario.model_dump()
        data.update(updates)
        scene = TendrilScene(type(scenario).model_validate(data), cache_images=cache_images)
        built.append(scene)
        return scene

    yield make
    for scene in built:
        scene.close()




@pytest.fixture(scope="session", name="free_port")
def free_port_fixture():
    """free_port() as a fixture, for the service tests."""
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
