"""How `tendril echo` and `tendril watch` read a payload, without a network: every key's schema, the
bounds checked before parsing, the escaping of hostile text, and which keys an identity may read."""

import json

import pytest

from tendril.echo import MAX_STATE_BYTES, check_tendril_key, decode, json_line, refused_subscription, safe_text, \
    text_line
from tendril.errors import InputError
from tendril.security import certs
from tendril.wire import ReplyMeta, RunStatus

STATUS = RunStatus(run_id="r1", learner="l1", status="running", iteration=3, total=10).to_json()


@pytest.mark.parametrize("key, payload, kind, field, value", [
    ("tendril/t1/link", b'{"loss": 0.2}', "link", "loss", 0.2),
    ("tendril/learner/runs/r1/status", STATUS, "status", "iteration", 3),
    ("tendril/learner/l1/runs/r1/status", STATUS, "status", "learner", "l1"),
    ("tendril/learner/runs/r1/cancel", b"", "cancel", "run_id", "r1"),
    ("tendril/t1/cmd", b'{"run": "a", "seq": 2, "op": "step", "action": 1}', "command", "action", 1),
    ("tendril/t1/state", b'{"run": null, "seq": null, "state": 3, "error": "no", "code": "invalid", "stamp": 1.0}',
     "error", "error", "no"),
])
def test_each_key_is_read_with_its_own_schema(key, payload, kind, field, value):
    decoded = decode(key, payload)
    assert (decoded.kind, decoded.fields[field], decoded.problem) == (kind, value, None)


@pytest.mark.parametrize("key, payload, says", [
    ("tendril/t1/state", b"{" * (MAX_STATE_BYTES + 1), f"more than the {MAX_STATE_BYTES} bytes"),
    ("tendril/t1/cmd", b" " * 5000, "5000 bytes, more than the 4096 allowed"),
    ("tendril/t1/cmd", b'{"run": "a", "seq": -1, "op": "step", "action": 1}', "seq"),
    ("tendril/t1/state", b"[1, 2]", "Input should be"),
    ("tendril/t1/state", b"7", "argument of type 'int'"),
    ("tendril/t1/camera", b"GIF89a", "not a PNG"),
    ("tendril/learner/runs/r1/status", b"\xff\xfe", "bad run status"),
])
def test_a_bad_payload_is_one_bad_record_with_its_reason_and_prefix(key, payload, says):
    decoded = decode(key, payload)
    assert decoded.kind == "bad" and says in decoded.problem and decoded.size == len(payload)
    assert decoded.fields["prefix"].startswith("b'") or decoded.fields["prefix"].startswith('b"')


def test_a_camera_picture_is_its_header_and_metadata_never_its_bytes():
    png = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\0\0\0\x40\0\0\0\x20\x08\x02" + b"\0" * 500
    meta = ReplyMeta(run="a", seq=1, state=8, valid=False, reason="limit", stamp=2.0)
    decoded = decode("tendril/t1/camera", png, meta.to_json())
    assert decoded.fields["png"] == {"width": 64, "height": 32, "bit_depth": 8, "colours": "rgb"}
    assert decoded.fields["reason"] == "limit" and decoded.message == meta
    line = text_line("tendril/t1/camera", 0.0, decoded)
    assert "camera 526B png 64x32 rgb8" in line and "IHDR" not in line
    assert decode("tendril/t1/camera", png).problem.startswith("bad camera metadata")


def test_unknown_keys_show_size_and_an_escaped_prefix():
    decoded = decode("tendril/somewhere/else/entirely", b"\x1b[2J" + b"x" * 100)
    assert decoded.kind == "unknown" and decoded.fields["prefix"] == repr(b"\x1b[2J" + b"x" * 20) + "..."


def test_hostile_text_is_escaped_and_cut_before_it_reaches_a_terminal():
    command = b'{"run": "\\u001b[31m\\u202eevil\\u0007", "seq": 1, "op": "goto", "state": 2}'
    line = text_line("tendril/t1/cmd", 0.0, decode("tendril/t1/cmd", command))
    assert "run=\\x1b[31m\\u202eevil\\x07" in line
    assert all(c.isprintable() for c in line)
    assert safe_text("y" * 500, 10) == "y" * 10 + "...(+490)"
    record = json.loads(json_line("tendril/t1/cmd", 1.5, decode("tendril/t1/cmd", command)))
    assert record["message"]["run"] == "\x1b[31m\u202eevil\x07" and record["time"] == 1.5
    assert json_line("tendril/t1/cmd", 1.5, decode("tendril/t1/cmd", command)).isascii()


@pytest.mark.parametrize("key", ["**", "robots/t1/state", "*/cmd", "tendril/a*b", "tendril//x", ""])
def test_keys_outside_tendril_or_malformed_are_refused(key):
    with pytest.raises(InputError) as refused:
        check_tendril_key(key)
    assert refused.value.exit_code == 2


def test_a_key_is_taken_canonical():
    assert check_tendril_key("tendril/**/**") == "tendril/**"
    assert check_tendril_key("tendril/*/camera") == "tendril/*/camera"


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    directory = tmp_path_factory.mktemp("pki")
    certs.init_ca(directory)
    for role, name in (("observer", "o1"), ("operator", "op")):
        certs.issue(directory, role, name)
    return directory


def test_the_keys_an_identity_may_not_subscribe_to_are_named(pki):
    observer = certs.tls_config(pki, "observer:o1", listen=False)
    assert refused_subscription(observer, "tendril/*/camera") is None
    assert refused_subscription(observer, "tendril/learner/runs/r1/status") is None
    for key in ("tendril/**", "tendril/t1/cmd"):
        assert "observer:o1 may subscribe to tendril/*/camera, tendril/*/state" in refused_subscription(observer, key)
    assert refused_subscription(certs.tls_config(pki, "operator:op", listen=False), "tendril/**") is None
    assert refused_subscription({}, "tendril/**") is None  # no certificate: no rules to go by
