"""`tendril deploy`: fetch a stored policy from the gateway and run it on a robot."""

from __future__ import annotations

import httpx
import numpy as np

from tendril.deployment import Episode, follow_policy
from tendril.errors import InputError
from tendril.policy_file import PolicyFile
from tendril.robot_client import RobotClient

from .remote import png_features, retransmit_after


def fetch_policy(api_url: str, policy: str, scenario: str, token: str | None = None) -> PolicyFile:
    """A policy by numeric id, or by alias (``latest``, ``production``, a tag of yours) in ``scenario``."""
    path = f"/policies/{policy}/download" if policy.isdigit() else f"/deployments/{scenario}/{policy}"
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    try:
        response = httpx.get(f"{api_url.rstrip('/')}{path}", headers=headers, timeout=30)
    except httpx.HTTPError as exc:
        raise InputError(f"cannot reach the gateway at {api_url}: {exc}") from None
    if response.status_code != 200:
        raise InputError(f"the gateway has no policy {policy!r} for scenario {scenario!r}: "
                         f"{response.status_code} {response.text[:200]}")
    return PolicyFile.model_validate_json(response.content)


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
