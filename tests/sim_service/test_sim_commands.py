"""The command rules on a real TendrilScene, without the network.

The scenario is planar plus a box beside the straight robot (bending the
proximal section towards +x hits it) and S7 forbidden: from the straight state
S8 (index 7) action 2 collides, action 3 enters S7, action 0 is free.
"""

import json

import cv2
import numpy as np
import pytest

from tendril.core.scenario import Scenario
from tendril.files import load_scenario
from tendril.wire import MAX_COMMAND_BYTES, Command, parse_state_message

STRAIGHT, FORBIDDEN = 7, 6
FREE, STAY, COLLIDING, INTO_FORBIDDEN = 0, 1, 2, 3


@pytest.fixture(scope="session")  # kept open: after a scene is closed, the next one's first picture is slow again
def handler():
    from tendril.robot_sim.commands import CommandHandler
    from tendril.robot_sim.scene import TendrilScene

    data = load_scenario("planar").model_dump()
    data["obstacles"] = [{"shape": "box", "position_m": [0.3, 0.0, 0.3], "half_size_m": [0.05, 0.05, 0.05]}]
    data["virtual_obstacles"] = {"states": ["S7"]}
    scenario = Scenario.model_validate(data)
    scene = TendrilScene(scenario)
    yield CommandHandler(scene, scenario)
    scene.close()


class Sender:
    """Numbers commands like a learner does: one run, increasing seq."""

    def __init__(self, handler, run):
        self.handler, self.run, self.seq = handler, run, 0

    def __call__(self, op, **fields):
        self.seq += 1
        reply = self.handler.handle(Command(run=self.run, seq=self.seq, op=op, **fields).to_json())
        return parse_state_message(reply.meta_json), reply


def test_move_rules(handler):
    send = Sender(handler, "rules")
    meta, reply = send("reset", state=STRAIGHT)
    assert (meta.state, meta.valid, meta.reason) == (STRAIGHT, True, None)
    assert (send("step", action=COLLIDING)[0].model_dump(include={"state", "valid", "reason"})) == {
        "state": STRAIGHT, "valid": False, "reason": "collision"}
    assert send("step", action=INTO_FORBIDDEN)[0].reason == "virtual"
    assert send("step", action=STAY)[0].model_dump(include={"state", "valid"}) == {"state": STRAIGHT, "valid": True}
    assert send("step", action=FREE)[0].state == 2
    meta, _ = send("step", action=FREE)  # proximal section already at its limit
    assert (meta.state, meta.valid, meta.reason) == (2, False, "limit")
    assert send("goto", state=FORBIDDEN)[0].model_dump(include={"state", "reason"}) == {"state": 2, "reason": "virtual"}
    assert send("goto", state=14)[0].model_dump(include={"state", "valid"}) == {"state": 14, "valid": True}
    assert handler.scene.state == 14


def test_reply_carries_the_camera_image_as_png(handler):
    meta, reply = Sender(handler, "png")("reset", state=STRAIGHT)
    bgr = cv2.imdecode(np.frombuffer(reply.png, np.uint8), cv2.IMREAD_COLOR)
    handler.scene.set_state(STRAIGHT)
    assert np.array_equal(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), handler.scene.render())
    assert reply.png.startswith(b"\x89PNG")


def test_a_duplicate_gets_the_first_reply_and_no_second_move(handler):
    handler.handle(Command(run="dup", seq=0, op="reset", state=STRAIGHT).to_json())
    right = Command(run="dup", seq=1, op="step", action=5).to_json()  # distal +1, repeatable: S8 -> S9 -> S10
    first = handler.handle(right)
    again = [handler.handle(right) for _ in range(3)]
    assert all(r == first for r in again)
    assert handler.scene.state == 8
    # the same seq in another run is another command (once that run has placed the robot)
    handler.handle(Command(run="dup-2", seq=0, op="goto", state=8).to_json())
    other = handler.handle(Command(run="dup-2", seq=1, op="step", action=5).to_json())
    assert parse_state_message(other.meta_json).state == 9


def test_a_step_from_a_run_that_did_not_place_the_robot_is_refused(handler):
    handler.handle(Command(run="a", seq=0, op="reset", state=STRAIGHT).to_json())
    stray = parse_state_message(handler.handle(Command(run="b", seq=0, op="step", action=5).to_json()).meta_json)
    assert stray.code == "unsynchronised" and handler.scene.state == STRAIGHT
    handler.handle(Command(run="b", seq=1, op="goto", state=3).to_json())  # run b takes the robot over
    late = parse_state_message(handler.handle(Command(run="a", seq=1, op="step", action=5).to_json()).meta_json)
    assert late.code == "unsynchronised" and handler.scene.state == 3  # a's old step does not move it


def test_a_failed_render_leaves_the_robot_unmoved(handler, monkeypatch):
    handler.handle(Command(run="r", seq=0, op="reset", state=STRAIGHT).to_json())

    def broken():
        raise RuntimeError("renderer lost")

    monkeypatch.setattr(handler.scene, "render", broken)
    with pytest.raises(RuntimeError, match="renderer lost"):
        handler.handle(Command(run="r", seq=1, op="step", action=5).to_json())
    assert handler.scene.state == STRAIGHT  # so the retransmission moves it once, not twice


@pytest.mark.parametrize(
    ("raw", "run", "seq", "message"),
    [
        (b"\xff\xfe garbage", None, None, "not UTF-8"),
        (b"{", None, None, "not JSON"),
        (b"[1, 2]", None, None, "JSON object"),
        (b"[" * 2000 + b"]" * 2000, None, None, "nested too deeply"),
        (b'{"run": "r", "seq": 5, "op": "fly", "action": 1}', "r", 5, "op"),
        (b'{"run": "r", "seq": 6, "op": "step", "action": 6}', "r", 6, "action 6 is outside 0..5"),
        (b'{"run": "r", "seq": 7, "op": "goto", "state": -1}', "r", 7, "state -1 is outside 0..14"),
        (b'{"run": "r", "seq": 8, "op": "reset", "state": 15}', "r", 8, "state 15 is outside 0..14"),
        (b'{"run": 3, "seq": true, "op": "step", "action": 1}', None, None, "run"),
        (json.dumps({"run": "r", "seq": 9, "op": "step", "action": 1, "pad": "x" * MAX_COMMAND_BYTES}).encode(),
         None, None, "more than the limit of 4096"),
    ],
)
def test_bad_commands_get_an_error_and_change_nothing(handler, raw, run, seq, message):
    handler.scene.set_state(STRAIGHT)
    reply = handler.handle(raw)
    error = parse_state_message(reply.meta_json)
    assert reply.png is None
    assert (error.run, error.seq, error.state) == (run, seq, STRAIGHT)
    assert message in error.error
    assert handler.scene.state == STRAIGHT
