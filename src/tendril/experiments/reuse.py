"""Policy reuse, measured (docs/reuse.md): what a stored policy saves a later deployment.

(a) In the same scene: steps from a random start to a state that sees the
    goal, following the stored policy against following an untrained one
    (theta = 0, nothing observed yet), on a robot over Zenoh.
(b) With the goal moved: iterations until the policy stops changing (the
    exit condition of Sec. III.C), warm-started from the stored theta against
    a cold start.
"""

from __future__ import annotations

import numpy as np

from tendril.policy_file import PolicyFile


def spread(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"n": int(v.size), "mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
            "median": float(np.median(v)), "p10": float(np.percentile(v, 10)), "p90": float(np.percentile(v, 90))}


def deployment_steps(session, robot: str, policy: PolicyFile, starts: list[int], seed: int, untrained: bool,
                     max_steps: int = 300) -> list[dict]:
    """One episode per start on ``robot``; the untrained policy has theta 0 and an empty memory."""
    from tendril.learner.deploy import deploy_on_robot

    if untrained:
        policy = policy.model_copy(update={"theta": (0.0, 0.0, 0.0), "memory": policy.memory.model_copy(
            update={"I_avg": [None] * len(policy.memory.I_avg), "S_obj": [None] * len(policy.memory.S_obj),
                    "blocked": []})})
    episodes = []
    for k, start in enumerate(starts):
        ep = deploy_on_robot(session, robot, policy, seed=seed * 100_003 + k, max_steps=max_steps, start_state=start)
        episodes.append({"start": start, "steps": ep.steps, "reached": ep.reached})
    return episodes

