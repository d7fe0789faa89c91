"""The motion model's wire fields: a step's draw key, and the outcome and target a reply reports."""

import pytest
from pydantic import ValidationError

from tendril.wire import Command, ReplyMeta, parse_state_message

BASE = {"run": "r", "seq": 1, "state": 8, "valid": True, "reason": None, "stamp": 1.0}


def test_a_reply_without_a_motion_model_is_written_as_before():
    assert ReplyMeta(**BASE).to_json() == b'{"run":"r","seq":1,"state":8,"valid":true,"reason":null,"stamp":1.0}'
    assert Command(run="r", seq=1, op="step", action=5).to_json() == b'{"run":"r","seq":1,"op":"step","action":5}'


def test_a_reply_with_an_outcome_round_trips():
    reply = ReplyMeta(**BASE, motion="slipped", target=9)
    back = parse_state_message(reply.to_json())
    assert (back.motion, back.target, back.state) == ("slipped", 9, 8)


@pytest.mark.parametrize("fields, words", [
    ({"motion": "failed"}, "motion and target come together"),
    ({"target": 3}, "motion and target come together"),
    ({"motion": "teleported", "target": 3}, "reached"),
    ({"valid": False, "reason": "limit", "motion": "failed", "target": 3}, "a refused command has no motion outcome"),
])
def test_inconsistent_outcomes_are_refused(fields, words):
    with pytest.raises(ValidationError, match=words):
        ReplyMeta(**{**BASE, **fields})


@pytest.mark.parametrize("fields, words", [
    ({"op": "reset", "state": 1, "draw": 3}, "only op 'step' takes 'draw'"),
    ({"op": "step", "action": 1, "draw": -1}, "greater than or equal to 0"),
    ({"op": "step", "action": 1, "draw": 2**63}, "less than or equal to"),
    ({"op": "step", "action": 1, "draw": "7"}, "valid integer"),
])
def test_bad_draw_keys_are_refused(fields, words):
    with pytest.raises(ValidationError, match=words):
        Command(run="r", seq=1, **fields)
