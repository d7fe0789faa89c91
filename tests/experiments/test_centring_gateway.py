"""A policy that learnt the centring feature, in the gateway: stored, served with four components, drawn."""

import numpy as np
from fastapi.testclient import TestClient
from tests.helpers.gateway import AUTH, TrainingDispatcher, api_settings, train_policy

from tendril.api.app import create_app
from tendril.core.feature_table import FeatureTable, FeatureTableEnv
from tendril.core.vectorized import train_vectorized
from tendril.files import load_scenario
from tendril.policy_file import PolicyFile, Provenance, build_policy_file


def centring_policy() -> PolicyFile:
    scenario = load_scenario("planar-centring")
    lattice = scenario.lattice()
    s_obj = [1.0 if k in (7, 8) else 0.0 for k in range(15)]
    table = FeatureTable(states=lattice.state_names, I_avg=[0.3 + 0.3 * s for s in s_obj], S_obj=s_obj,
                         C=[0.05 if k == 7 else 0.6 if k == 8 else 1.0 for k in range(15)])
    res = train_vectorized(lattice, FeatureTableEnv(lattice, table), scenario.learning, 0, [0, 8], iterations=300)
    memories = [type(res.memory)(*(x[k] for x in res.memory.arrays())) for k in range(2)]
    provenance = Provenance(run_id="centring-1", seed=0, alpha=0.1, beta=0.3, gamma=0.95, iterations=300,
                            executions=2, robot=["centring-1"])
    return build_policy_file(scenario, res.theta, res.w, memories, [0, 8], res.states.tolist(),
                             res.theta_history.mean(axis=1), provenance)


def upload(client: TestClient, policy: PolicyFile) -> int:
    reply = client.post("/policies", content=policy.model_dump_json(),
                        headers={**AUTH, "Content-Type": "application/json"})
    assert reply.status_code == 201, reply.text
    return reply.json()["id"]


def test_a_four_component_policy_is_stored_served_and_drawn(tmp_path):
    app = create_app(api_settings(tmp_path), dispatcher=lambda registry: TrainingDispatcher(registry))
    with TestClient(app) as client:
        policy = centring_policy()
        four, three = upload(client, policy), upload(client, train_policy())
        assert PolicyFile.model_validate_json(client.get(f"/policies/{four}/download").content) == policy
        theta = client.get(f"/policies/{four}/theta").json()
        assert theta["components"] == ["dI_avg", "dS_obj", "B", "dC"] and len(theta["theta"]) == 4
        assert np.allclose(theta["theta_history"][-1], policy.theta)
        assert client.get(f"/policies/{three}/theta").json()["components"] == ["dI_avg", "dS_obj", "B"]
        page = client.get(f"/ui/policies/{four}")
        assert page.status_code == 200 and 'data-component="3"' in page.text and "ΔC (centring)" in page.text
        plain = client.get(f"/ui/policies/{three}")
        assert plain.status_code == 200 and 'data-component="3"' not in plain.text
        compare = client.get(f"/ui/compare?ids={four},{three}")
        assert compare.status_code == 200 and compare.text.count('class="panel-label"') == 4
