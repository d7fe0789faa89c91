"""Delay changes how long learning takes, never what is learned."""

import numpy as np

from tendril.link import LinkChange
from tendril.robot_client import RobotClient
from tests.helpers.learner import train_policy

HARSH = LinkChange(delay_ms=20.0, jitter_ms=12.0, loss=0.05, duplicate=0.05, reorder=0.05)


def set_link(session, robot, change):
    client = RobotClient(session, robot)
    try:
        return client.link(change)
    finally:
        client.close()


def test_a_harsh_link_gives_the_same_policy(session, planar_scenario, tmp_path):
    for robot in ("slow-1", "slow-2"):
        link = set_link(session, robot, HARSH)
        assert link.jitter_ms >= link.delay_ms / 2 and link.loss == 0.05
    clear = train_policy(session, planar_scenario, ["clear-1", "clear-2"], tmp_path, "clear", iterations=60)
    harsh = train_policy(session, planar_scenario, ["slow-1", "slow-2"], tmp_path, "harsh", iterations=60)
    assert harsh.provenance.link_profile == "none"  # the change started from the robot's profile
    assert np.array_equal(clear.theta, harsh.theta) and np.array_equal(clear.w, harsh.w)
    assert [e.theta for e in clear.executions] == [e.theta for e in harsh.executions]
    assert clear.memory == harsh.memory
