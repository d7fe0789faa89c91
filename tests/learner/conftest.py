"""A router and a robot service as separate processes, and a learner session in this one."""

import pytest

from tendril.files import load_scenario
from tendril.processes import ProcessGroup, free_port, start_router, start_sim
from tendril.zenoh_config import open_session

ROBOTS = ("clear-1", "clear-2", "slow-1", "slow-2")


@pytest.fixture(scope="session")
def pipeline(tmp_path_factory):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ProcessGroup(tmp_path_factory.mktemp("logs")) as group:
        start_router(group, endpoint)
        start_sim(group, endpoint, ROBOTS)
        yield group, endpoint


@pytest.fixture(scope="session")
def endpoint(pipeline):
    return pipeline[1]


@pytest.fixture(scope="session")
def session(endpoint):
    s = open_session("client", connect=[endpoint])
    yield s
    s.close()


@pytest.fixture(scope="session")
def planar_scenario():
    return load_scenario("planar")
