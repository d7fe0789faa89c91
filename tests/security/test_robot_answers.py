"""What a learner believes of a robot's answers: ids from keys, pictures from their headers.

Access control binds what a robot may answer on (`tendril/<its id>/info`), not what its answer
says: a robot that answers the discovery query as another must not invent that robot, and a
picture is checked against the scenario's camera before it is decoded or kept.
"""

import time

import pytest

from tendril.files import load_scenario
from tendril.link import LinkSettings, LinkStats
from tendril.processes import ProcessGroup, free_port, start_router
from tendril.robot_client import discover_robots
from tendril.wire import RobotInfo, robot_keys
from tendril.zenoh_config import open_session


def info(robot: str, version: str) -> bytes:
    scenario = load_scenario("planar")
    stats = LinkStats(queued=0, queued_bytes=0, lost=0, dropped_full=0)
    return RobotInfo(robot=robot, version=version, scenario=scenario, lattice=scenario.lattice().describe(),
                     link=LinkSettings(), state=0, max_command_bytes=4096,
                     link_stats={"inbound": stats, "outbound": stats}).to_json()


@pytest.fixture()
def session():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ProcessGroup() as group:
        start_router(group, endpoint)
        session = open_session("client", connect=[endpoint], connect_timeout_s=5)
        yield session
        session.close()


def serve(session, robot, payload):
    key = robot_keys(robot).info
    return session.declare_queryable(key, lambda query: query.reply(key, payload))


def test_a_robot_answering_as_another_is_not_believed(session):
    queryables = [serve(session, "victim", info("victim", "real")),
                  serve(session, "liar", info("ghost", "forged"))]  # on its own key, as the ACL allows
    try:
        deadline = time.monotonic() + 10
        while not (found := discover_robots(session, timeout_s=0.5)) and time.monotonic() < deadline:
            pass  # until the router routes the query to the new queryables
    finally:
        for queryable in queryables:
            queryable.undeclare()
    assert [(i.robot, i.version) for i in found] == [("victim", "real")]


def test_an_oversized_info_answer_is_refused_before_it_is_parsed(session):
    from tendril.errors import InputError
    from tendril.robot_client import MAX_INFO_BYTES, parse_robot_info
    from tendril.wire import parse_link_change

    huge = info("victim", "real")[:-1] + b" " * MAX_INFO_BYTES + b"}"  # valid JSON, only too big
    with pytest.raises(InputError, match="robot info: .* bytes, more than"):
        parse_robot_info(huge)
    with pytest.raises(InputError, match="link change: .* bytes, more than"):
        parse_link_change(b'{"loss": 0.1' + b" " * 5000 + b"}")
    queryables = [serve(session, "victim", info("victim", "real")), serve(session, "bloated", huge)]
    try:
        deadline = time.monotonic() + 10
        while not (found := discover_robots(session, timeout_s=0.5)) and time.monotonic() < deadline:
            pass
    finally:
        for queryable in queryables:
            queryable.undeclare()
    assert [i.robot for i in found] == ["victim"]


def test_a_camera_picture_is_checked_from_its_header_before_it_is_decoded():
    import cv2
    import numpy as np

    from tendril.robot_client import check_camera_png

    ok, png = cv2.imencode(".png", np.zeros((64, 64, 3), np.uint8))
    check_camera_png(png.tobytes(), 64, 64)
    # a tiny file declaring 20000 x 20000 pixels (1.2 GB decoded) is refused from its header
    bomb = bytearray(png.tobytes())
    bomb[16:24] = (20000).to_bytes(4, "big") * 2
    with pytest.raises(ValueError, match="20000x20000"):
        check_camera_png(bytes(bomb), 64, 64)
    with pytest.raises(ValueError, match="too large"):
        check_camera_png(png.tobytes() + b"\0" * (3 * 64 * 64 + 65 * 1024), 64, 64)
    with pytest.raises(ValueError, match="not a PNG"):
        check_camera_png(b"GIF89a" + b"\0" * 100, 64, 64)


def test_a_link_answer_is_bounded_and_an_error_answer_is_cut_short(session):
    """What the gateway (setting a run's link_profile) and operators read back from a robot's link key."""
    from tendril.errors import InputError
    from tendril.link import LinkSettings
    from tendril.robot_client import MAX_ERROR_CHARS, set_link_profile

    bloated = LinkSettings().to_json()[:-1] + b" " * 10_000 + b"}"  # valid JSON, only too big
    keys = robot_keys("bloated").link, robot_keys("ranter").link
    queryables = [session.declare_queryable(keys[0], lambda q: q.reply(keys[0], bloated)),
                  session.declare_queryable(keys[1], lambda q: q.reply_err(b"x" * 1_000_000))]
    try:
        time.sleep(0.5)  # until the router routes queries to them
        with pytest.raises(InputError, match="link reply: .* bytes, more than"):
            set_link_profile(session, ["bloated"], "lan", timeout_s=5)
        with pytest.raises(InputError) as refused:
            set_link_profile(session, ["ranter"], "lan", timeout_s=5)
    finally:
        for queryable in queryables:
            queryable.undeclare()
    assert len(str(refused.value)) < MAX_ERROR_CHARS + 300
