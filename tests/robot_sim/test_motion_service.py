"""The robot applies the motion model in its own scene and reports what it reached (core/motion.py)."""

import json

import pytest

from tendril.core.motion import motion_uniforms, resolve_move, step_key
from tendril.files import load_scenario
from tendril.link import LINK_PROFILES
from tendril.robot_client import RobotClient
from tendril.robot_sim.commands import CommandHandler
from tendril.wire import parse_state_message
from tendril.zenoh_config import open_session

S8, S9 = 7, 8
RIGHT, STAY, UP = 5, 1, 0


def command(run, seq, op, **fields):
    return json.dumps({"run": run, "seq": seq, "op": op, **fields}).encode()


def meta(reply):
    return parse_state_message(reply.meta_json)


@pytest.fixture
def wobbly(make_scene):
    """A handler over a planar scene that fails 30 % and slips 30 % of its moves, taking 0.5 s a move."""
    slept = []
    scene = make_scene(motion={"fail_probability": 0.3, "slip_probability": 0.3, "duration_s": 0.5, "seed": 9})
    return CommandHandler(scene, sleep=slept.append), slept


def test_each_outcome_is_the_one_its_key_draws_and_is_reported(wobbly):
    handler, slept = wobbly
    motion = handler.scene.scenario.motion
    handler.handle(command("r", 0, "goto", state=S8))
    seen = set()
    for seq in range(1, 40):
        key = step_key(0, 0, seq)
        handler.handle(command("r", 100 + seq, "goto", state=S8))
        reply = meta(handler.handle(command("r", seq, "step", action=RIGHT, draw=key)))
        expected, outcome = resolve_move(motion, motion_uniforms(motion.seed, key), S8, S9, [3, 9, 13])
        assert (reply.state, reply.motion, reply.target, reply.valid) == (expected, outcome, S9, True)
        assert handler.scene.state == expected
        seen.add(outcome)
    assert seen == {"reached", "failed", "slipped"}
    assert slept == [0.5] * 39  # every move takes its time, a failed one too


def test_a_failed_move_stays_put_and_a_duplicate_is_not_drawn_again(wobbly):
    handler, _ = wobbly
    motion = handler.scene.scenario.motion
    key = next(k for k in range(1000) if motion_uniforms(motion.seed, k)[0] < motion.fail_probability)
    handler.handle(command("f", 0, "goto", state=S8))
    first = handler.handle(command("f", 1, "step", action=RIGHT, draw=key))
    assert (meta(first).state, meta(first).motion) == (S8, "failed")
    assert handler.handle(command("f", 1, "step", action=RIGHT, draw=key)) is first


def test_stays_and_refused_moves_have_no_outcome_nor_duration(wobbly):
    handler, slept = wobbly
    handler.handle(command("s", 0, "goto", state=2))  # S3, top row: up leaves the lattice
    stay = meta(handler.handle(command("s", 1, "step", action=STAY, draw=5)))
    limit = meta(handler.handle(command("s", 2, "step", action=UP, draw=6)))
    assert (stay.motion, stay.target, stay.state) == (None, None, 2)
    assert (limit.valid, limit.reason, limit.motion) == (False, "limit", None)
    assert slept == []


def test_without_a_key_the_robot_draws_from_its_own_seeded_stream(make_scene):
    def outcomes():
        scene = make_scene(motion={"fail_probability": 0.4, "slip_probability": 0.4, "seed": 1})
        handler = CommandHandler(scene)
        results = []
        for seq in range(30):
            handler.handle(command("o", 1000 + seq, "goto", state=S8))
            results.append(meta(handler.handle(command("o", seq, "step", action=RIGHT))).state)
        return results

    first = outcomes()
    assert first == outcomes() and len(set(first)) > 1


def test_the_default_scenario_replies_as_before(planar_scene):
    handler = CommandHandler(planar_scene)
    handler.handle(command("d", 0, "goto", state=S8))
    reply = handler.handle(command("d", 1, "step", action=RIGHT, draw=3))
    assert set(json.loads(reply.meta_json)) == {"run", "seq", "state", "valid", "reason", "stamp"}
    assert meta(reply).state == S9


def test_a_draw_on_a_goto_is_refused(planar_scene):
    error = parse_state_message(CommandHandler(planar_scene).handle(command("g", 0, "goto", state=1, draw=3)).meta_json)
    assert "only op 'step' takes 'draw'" in error.error


def test_a_real_robot_service_applies_the_model_and_reports_it(router_endpoint, sim_host):
    from tendril.robot_sim.service import SimHost

    scenario = load_scenario("planar").model_copy(update={"motion": load_scenario("planar").motion.model_copy(
        update={"fail_probability": 0.5, "slip_probability": 0.5, "seed": 4})})
    robot_session = open_session("client", connect=[router_endpoint])
    learner_session = open_session("client", connect=[router_endpoint])
    try:
        with SimHost(robot_session, scenario, ["wobbly"], LINK_PROFILES["none"]) as host:
            assert host.robots["wobbly"].info().scenario.motion.slip_probability == 0.5
            outcomes = {}
            for run in ("one", "two"):  # two runs, the same keys: the same outcomes
                with RobotClient(learner_session, "wobbly", run=run, retransmit_s=2.0) as client:
                    got = []
                    for t in range(12):
                        client.goto(S8)
                        reply = client.submit("step", action=RIGHT, draw=step_key(1, 0, t)).result().meta
                        assert reply.target == S9 and reply.state in (S8, 3, 9, 13)
                        got.append((reply.state, reply.motion))
                    outcomes[run] = got
            assert outcomes["one"] == outcomes["two"]
            assert {m for _, m in outcomes["one"]} == {"failed", "slipped"}
    finally:
        robot_session.close()
        learner_session.close()
