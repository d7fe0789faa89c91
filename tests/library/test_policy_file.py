import json

import numpy as np
import pytest
from pydantic import ValidationError

from tendril.core.tables import scene_tables
from tendril.core.vectorized import train_vectorized
from tendril.policy_file import PolicyFile, Provenance, build_policy_file


def make_policy(planar, paper_env, starts=(0, 8)):
    lat = planar.lattice()
    res = train_vectorized(lat, paper_env, planar.learning, 0, list(starts), iterations=300)
    memories = [type(res.memory)(*(getattr(res.memory, k)[i] for k in ("seen", "i_avg", "s_obj", "blocked")))
                for i in range(len(starts))]
    prov = Provenance(run_id="r1", seed=0, alpha=0.1, beta=0.3, gamma=0.95, iterations=300,
                      executions=len(starts), robot=["tendril-1"])
    return res, build_policy_file(planar, res.theta, res.w, memories, list(starts), res.states.tolist(),
                                  res.theta_history.mean(axis=1), prov)


def test_policy_file_round_trips_and_reproduces_the_table(planar, paper_env):
    res, policy = make_policy(planar, paper_env)
    back = PolicyFile.model_validate(json.loads(policy.model_dump_json()))
    assert back == policy
    scene = scene_tables(planar.lattice(), res.memory, res.theta)  # Table I's scene reading
    assert np.allclose(np.asarray(back.table.percent), scene.mean(0).T * 100, atol=1e-3)
    assert back.probabilities().shape == (15, 6)
    assert len(back.theta_history) == 301


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(theta=[1, 2]), "theta"),
    (lambda d: d["memory"].update(S_obj=[0.1] * 3), "one per state"),
    (lambda d: d["memory"].update(blocked=[[99, 0]]), "outside"),
    (lambda d: d["table"].update(percent=[[0.0] * 15] * 5), "6 rows"),
    (lambda d: d.update(format="pickle"), "format"),
    (lambda d: d.update(thumbnails={"S99": "iVBORw0KGgo="}), "S99"),
    (lambda d: d.update(thumbnails={"S1": "bm90IGEgcG5n"}), "base64 PNG"),
])
def test_bad_policy_files_are_rejected(planar, paper_env, mutate, message):
    _, policy = make_policy(planar, paper_env)
    data = json.loads(policy.model_dump_json())
    mutate(data)
    with pytest.raises(ValidationError, match=message):
        PolicyFile.model_validate(data)


def test_nan_is_rejected(planar, paper_env):
    _, policy = make_policy(planar, paper_env)
    data = json.loads(policy.model_dump_json())
    data["theta"][0] = float("nan")
    with pytest.raises(ValidationError, match="finite"):
        PolicyFile.model_validate_json(json.dumps(data))
