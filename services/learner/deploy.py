"""`tendril deploy`: fetch a stored policy from the gateway and run it on a robot."""

from __future__ import annotations

import numpy as np

from tendril.deployment import Episode, follow_policy
from tendril.errors import InputError
from tendril.gateway_client import GatewayClient, GatewayError
from tendril.policy_file import PolicyFile
from tendril.robot_client import RobotClient

from .remote import png_features, retransmit_after


def fetch_policy(api_url: str, policy: str, scenario: str, token: str | None = None) -> PolicyFile:
    """A policy by numeric id, or by alias (``latest``, ``production``, a tag of yours) in ``scenario``."""
    with GatewayClient(api_url, token, timeout_s=30, attempts=3) as gateway:
        try:
            return gateway.fetch_policy(policy, scenario)
        except GatewayError as exc:  # the user's to act on: printed, no traceback
            raise InputError(str(exc)) from None


def deploy_on_robot(session, robot: str, policy: PolicyFile, seed: int = 0, max_steps: int = 200,
                    start_state: int | None = None) -> Episode:
    client = RobotClient(session, robot)
    try:
        info = client.info()
        if info.lattice != policy.scenario.lattice().describe():
            raise InputError(f"robot {robot!r} serves {info.scenario.name!r}; the policy is for "
                             f"{policy.scenario.name!r}, another lattice")
        client.retransmit_s = retransmit_after(info.link)
        segmentation = policy.scenario.segmentation
        start = info.state if start_state is None else start_state
        first = client.goto(start)

        def step(action: int):
            reply = client.step(action)
            return (reply.meta.state, reply.meta.valid, *png_features(reply.png, segmentation))

        return follow_policy(policy.scenario.lattice(), policy.theta, policy.feature_memory(), first.meta.state,
                             png_features(first.png, segmentation), step, np.random.default_rng(seed), max_steps)
    finally:
        client.close()
