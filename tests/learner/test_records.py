"""The typed execution record reads a run directory's JSON and writes it back byte for byte."""

import json

import numpy as np

from tendril.core.qac import QAC, Convergence, execution_rng
from tendril.files import load_scenario, write_json
from tendril.learner.record import ExecutionRecord


def as_written_before(agent, history, images, done):
    """An execution's record as RemoteExecution wrote it before records were typed (done-<k>.json, live.json)."""
    return {"index": 2, "start_state": 6, "robot": "clear-1", "agent": agent.to_dict() if agent else None,
            "history": history, "images": images, "done": done}


def test_a_record_reads_and_writes_the_files_of_before(tmp_path):
    scenario = load_scenario("planar")
    lattice, learning = scenario.lattice(), scenario.learning
    agent = QAC.start(lattice, learning, execution_rng(4, 2), 6, 0.25, 0.5, convergence=Convergence(50, 1e-3))
    rng = np.random.default_rng(0)
    history = [agent.theta.tolist()]
    for _ in range(30):
        agent.observe(int(rng.integers(lattice.n_states)), bool(rng.random() < 0.8), float(rng.random()),
                      float(rng.random()))
        history.append(agent.theta.tolist())

    for old in (as_written_before(agent, history, {"S7": "iVBORw0KGgo="}, agent.done),
                as_written_before(None, [], {}, False)):  # live.json's record of an execution not started
        write_json(tmp_path / "old.json", old)
        record = ExecutionRecord.from_dict(json.loads((tmp_path / "old.json").read_text()))
        write_json(tmp_path / "new.json", record.to_dict())
        assert (tmp_path / "new.json").read_bytes() == (tmp_path / "old.json").read_bytes()

    record = ExecutionRecord.from_dict(json.loads(json.dumps(as_written_before(agent, history, {}, False))))
    final = record.final
    assert np.array_equal(final.theta, agent.theta) and np.array_equal(final.w, agent.w) and final.state == agent.state
    assert np.array_equal(final.feature_memory().s_obj, agent.memory.s_obj, equal_nan=True)
    assert record.theta_history().shape == (31, 3) and final.converged_at == agent.convergence.converged_at
    assert QAC.from_dict(lattice, learning, final.to_dict()).to_dict() == agent.to_dict()  # resumes exactly
