from tendril.learner.train import train


def train_policy(session, scenario, robots, tmp_path, run_id, iterations=60, executions=2, seed=3, **kw):
    return train(session, scenario, list(robots), iterations=iterations, seed=seed, executions=executions,
                 run_id=run_id, runs_dir=tmp_path / "runs", **kw)
