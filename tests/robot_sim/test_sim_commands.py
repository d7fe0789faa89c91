"""The command rules on a real TendrilScene, without the network.

The scenario is planar plus a box beside the straight robot (bending the
proximal section towards +x hits it) and S7 forbidden: from the straight state
S8 (index 7) action 2 collides, action 3 enters S7, action 0 is free.
"""

import itertools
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
    data["obstacles"] = [{"shape": "box", "position_m": [0.42, 0.0, 0.42], "half_size_m": [0.07, 0.07, 0.07]}]
    data["virtual_obstacles"] = {"states": ["S7"]}
    scenario = Scenario.model_validate(data)
    scene = TendrilScene(scenario)
    yield CommandHandler(scene)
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
        # run and seq are echoed only when a valid command could carry them
        (json.dumps({"run": "r", "seq": 2**70, "op": "step", "action": 1}).encode(), "r", None, "seq"),
        (b'{"run": "r", "seq": -5, "op": "step", "action": 1}', "r", None, "seq"),
        (json.dumps({"run": "x" * 129, "seq": 10, "op": "step", "action": 1}).encode(), None, 10, "run"),
        (b'{"run": "", "seq": 11, "op": "step", "action": 1}', None, 11, "run"),
        (json.dumps({"run": "x" * 128, "seq": 2**63 - 1, "op": "step", "action": 9}).encode(),
         "x" * 128, 2**63 - 1, "action 9 is outside"),
        (json.dumps({"run": "x" * 10_000, "seq": 12, "op": "step", "action": 1}).encode(),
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


def test_an_error_text_stays_short_however_many_fields_are_wrong(handler):
    from tendril.robot_sim.commands import MAX_ERROR_CHARS

    command = {"run": "r", "seq": 1, "op": "step", "action": 1}
    command.update({f"{i:x}": 0 for i in range(500)})  # 4 KB of unknown fields, an error each
    raw = json.dumps(command, separators=(",", ":")).encode()
    assert len(raw) <= MAX_COMMAND_BYTES
    reply = handler.handle(raw)
    error = parse_state_message(reply.meta_json)
    assert error.error.startswith("invalid command: 0: Extra inputs are not permitted")
    assert error.error.endswith("more characters)") and len(error.error) < MAX_ERROR_CHARS + 40
    assert len(reply.meta_json) < len(raw)  # no amplification: the answer is smaller than the question


def ticking(handler, monkeypatch):
    """A clock that moves on every reply, so a re-applied command is told from a remembered one."""
    ticks = itertools.count(1000)
    monkeypatch.setattr(handler, "clock", lambda: float(next(ticks)))


def reset_of(run):
    return Command(run=run, seq=0, op="reset", state=STRAIGHT).to_json()


def test_a_flood_of_distinct_runs_grows_no_map_beyond_the_reply_cache(handler, monkeypatch):
    from tendril.robot_sim.commands import REPLY_CACHE_ENTRIES

    ticking(handler, monkeypatch)
    runs = [f"flood-{i:05d}" for i in range(REPLY_CACHE_ENTRIES + 500)]
    first = {run: handler.handle(reset_of(run)) for run in runs}
    for run in runs:  # steps from runs that do not own the robot: refused, and remembered nowhere
        handler.handle(Command(run=f"stray-{run}", seq=1, op="step", action=FREE).to_json())
    sizes = {name: len(v) for name, v in vars(handler).items() if isinstance(v, dict | list | set | tuple)}
    assert max(sizes.values()) == REPLY_CACHE_ENTRIES, sizes  # the reply cache, full; nothing larger
    assert handler.handle(reset_of(runs[-1])) == first[runs[-1]]  # the newest is still remembered
    assert handler.handle(reset_of(runs[0])) != first[runs[0]]  # the oldest was forgotten: applied as new


def test_the_reply_cache_stays_within_its_byte_bound(handler, monkeypatch):
    from tendril.robot_sim import commands

    ticking(handler, monkeypatch)
    size = handler.handle(reset_of("bytes-00")).size  # every reply here is as large: same state, same run length
    monkeypatch.setattr(commands, "REPLY_CACHE_BYTES", int(3.5 * size))  # room for three
    runs = [f"bytes-{i:02d}" for i in range(1, 11)]
    first = {run: handler.handle(reset_of(run)) for run in runs}
    assert all(handler.handle(reset_of(run)) == first[run] for run in runs[-3:])
    assert handler.handle(reset_of(runs[-4])) != first[runs[-4]]
