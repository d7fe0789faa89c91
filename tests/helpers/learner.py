import threading
import time

from tendril.learner.train import train


def train_policy(session, scenario, robots, tmp_path, run_id, iterations=60, executions=2, seed=3, **kw):
    return train(session, scenario, list(robots), iterations=iterations, seed=seed, executions=executions,
                 run_id=run_id, runs_dir=tmp_path / "runs", **kw)


def learn_across_a_robot_restart(learn, progress: list, robot, at: int, restart, join_s: float) -> bool:
    """Run ``learn`` in a thread; once ``progress`` passes ``at``, SIGKILL ``robot``, call ``restart`` a
    second later and wait for the learner. Whether it finished within ``join_s``."""
    learner = threading.Thread(target=learn)
    learner.start()
    while not progress or progress[-1] < at:
        time.sleep(0.02)
    robot.kill()
    time.sleep(1.0)
    restart()
    learner.join(join_s)
    return not learner.is_alive()
