"""`tendril echo KEY`: every message put on a Tendril key expression, decoded, one line each.

What `ros2 topic echo` is to ROS. Each payload is read with the project's own wire schemas
(tendril.wire, tendril.link), its size checked before any parser sees it: commands, replies,
camera pictures (their size, dimensions and metadata, never their bytes), link changes, run
statuses. Anything else, or anything that does not decode, is printed as its size and a short
escaped prefix, with the reason. Every byte is treated as hostile: text from a payload is
escaped before it reaches the terminal (no control sequences), and cut short.

``decode(key, payload, attachment)`` is the decoder, shared with `tendril watch`.
"""

from __future__ import annotations

import datetime
import json
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Annotated, Any

import typer
from pydantic import BaseModel, ValidationError

from .errors import InputError, describe_briefly
from .options import Connect, ZenohConfig

SCOPE = "tendril/**"  # echo reads Tendril's keys, nothing else behind the router
PREFIX_BYTES = 24  # of a payload that does not decode
MAX_TEXT_CHARS = 160  # of any one value taken from a payload, in a text line
MAX_KEY_CHARS = 120
LINES_WAITING = 1024  # decoded but not printed yet; beyond, lines are dropped and counted
# A state message is a reply (about 100 bytes) or an error of at most 1024 characters: the bound of
# a run status is ample, and a larger one is refused before it is parsed.
MAX_STATE_BYTES = 32_768
MAX_ANY_BYTES = 64 * 1024 * 1024  # beyond this not even a prefix is copied out of zenoh's buffer
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_COLOURS = {0: "grey", 2: "rgb", 3: "palette", 4: "grey+alpha", 6: "rgba"}
ROBOT_KEYS = ("cmd", "camera", "state", "info", "link")


@dataclass(frozen=True)
class Decoded:
    """One message as echo and watch see it: its kind, what it says, or why it could not be read."""

    kind: str  # command, reply, error, camera, link, status, cancel, info, unknown, bad
    size: int
    fields: dict[str, Any] = field(default_factory=dict)  # JSON-able
    problem: str | None = None  # set for kind "bad"
    message: BaseModel | None = None  # the parsed wire message (a camera's: its ReplyMeta)


def _prefix(data: bytes) -> str:
    shown = repr(data[:PREFIX_BYTES])  # bytes' repr is ASCII with every odd byte escaped
    return shown + ("..." if len(data) > PREFIX_BYTES else "")


def png_header(png: bytes) -> dict[str, Any]:
    """Width, height, bit depth and colours of a PNG, from its header alone (no pixel is decoded)."""
    if len(png) < 26 or png[:8] != PNG_SIGNATURE or png[12:16] != b"IHDR":
        raise ValueError("not a PNG")
    return {"width": int.from_bytes(png[16:20], "big"), "height": int.from_bytes(png[20:24], "big"),
            "bit_depth": png[24], "colours": PNG_COLOURS.get(png[25], f"type {png[25]}")}


def _model(message: BaseModel, kind: str, size: int) -> Decoded:
    return Decoded(kind, size, message.model_dump(mode="json", exclude_none=kind == "command"), message=message)


def _decode_robot(suffix: str, data: bytes, attachment: bytes | None) -> Decoded:
    from .robot_client import parse_robot_info
    from .wire import MAX_COMMAND_BYTES, Command, ErrorReply, ReplyMeta, parse_bounded, parse_link_change, \
        parse_state_message

    if suffix == "cmd":
        return _model(parse_bounded(Command, data, MAX_COMMAND_BYTES, "command"), "command", len(data))
    if suffix == "state":
        if len(data) > MAX_STATE_BYTES:
            raise InputError(f"bad state message: more than the {MAX_STATE_BYTES} bytes allowed")
        message = parse_state_message(data)
        return _model(message, "error" if isinstance(message, ErrorReply) else "reply", len(data))
    if suffix == "camera":
        picture = png_header(data)
        meta = parse_bounded(ReplyMeta, attachment or b"", MAX_COMMAND_BYTES, "camera metadata")
        return Decoded("camera", len(data), {"png": picture, **meta.model_dump(mode="json")}, message=meta)
    if suffix == "link":
        return _model(parse_link_change(data), "link", len(data))
    info = parse_robot_info(data)  # info is a queryable; a put there is odd, but it is read the same way
    return Decoded("info", len(data), {"robot": info.robot, "scenario": info.scenario.name, "state": info.state,
                                        "link": info.link.profile}, message=info)


def _decode_learner(parts: list[str], data: bytes) -> Decoded | None:
    from .wire import parse_run_status

    if parts[-1] == "status" and "runs" in parts[2:4]:
        return _model(parse_run_status(data), "status", len(data))
    if parts[-1] == "cancel" and parts[2] == "runs":
        return Decoded("cancel", len(data), {"run_id": parts[3]})
    return None


def decode(key: str, payload: bytes, attachment: bytes | None = None) -> Decoded:
    """The message put on ``key``, decoded by the key's schema; never raises on a bad payload."""
    parts = key.split("/")
    try:
        if len(parts) == 3 and parts[2] in ROBOT_KEYS:
            return _decode_robot(parts[2], payload, attachment)
        if len(parts) in (5, 6) and parts[1] == "learner" and (found := _decode_learner(parts, payload)):
            return found
    except (InputError, ValidationError, ValueError, TypeError, AttributeError) as exc:
        problem = describe_briefly(exc) if isinstance(exc, ValidationError) else str(exc)
        return Decoded("bad", len(payload), {"prefix": _prefix(payload)}, problem=problem)
    return Decoded("unknown", len(payload), {"prefix": _prefix(payload)})


def safe_text(value: object, limit: int = MAX_TEXT_CHARS) -> str:
    """``value`` as text fit for a terminal: control and format characters escaped, cut at ``limit``."""
    text = value if isinstance(value, str) else json.dumps(value, ensure_ascii=False, separators=(",", ":"))
    shown = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text[:limit])
    return shown + (f"...(+{len(text) - limit})" if len(text) > limit else "")


def _clock(when: float) -> str:
    return datetime.datetime.fromtimestamp(when).strftime("%H:%M:%S.%f")[:-3]


def text_line(key: str, when: float, decoded: Decoded) -> str:
    """``HH:MM:SS.mmm KEY KIND SIZE field=value ...``, each value escaped and bounded."""
    values = dict(decoded.fields)
    picture = values.pop("png", None)
    head = [_clock(when), safe_text(key, MAX_KEY_CHARS), decoded.kind, f"{decoded.size}B"]
    if picture:
        head.append(f"png {picture['width']}x{picture['height']} {picture['colours']}{picture['bit_depth']}")
    if decoded.problem:
        head.append(f"({safe_text(decoded.problem)})")
    return " ".join(head + [f"{name}={safe_text(value)}" for name, value in values.items()])


def json_line(key: str, when: float, decoded: Decoded) -> str:
    """One JSON object: time, key, kind, size, the decoded fields, and the problem if any (ASCII only)."""
    record = {"time": round(when, 6), "key": key, "kind": decoded.kind, "size": decoded.size, "message": decoded.fields}
    if decoded.problem:
        record["problem"] = decoded.problem
    return json.dumps(record, ensure_ascii=True)  # control characters come out as \u escapes


def check_tendril_key(key: str) -> str:
    """The key expression, canonical, or InputError when it is not one or reaches outside tendril/**."""
    import zenoh

    shown = safe_text(key, 60)
    try:
        expr = zenoh.KeyExpr.autocanonize(key)
    except (zenoh.ZError, ValueError) as exc:
        why = str(exc).split(" at /")[0].rsplit("`: ", 1)[-1]  # zenoh's reason, without its source location
        raise InputError(f"{shown!r} is not a key expression ({why}); e.g. tendril/tendril-1/state") from None
    if not zenoh.KeyExpr(SCOPE).includes(expr):
        raise InputError(f"{shown!r} is outside {SCOPE}: echo reads Tendril's keys only")
    return str(expr)


def refused_subscription(document: dict[str, Any], key: str) -> str | None:
    """Why the router's access control (tendril.security.acl) refuses a subscriber on ``key`` for the
    config's certificate, or None when its role may subscribe there or the config names no certificate.
    Zenoh refuses such a subscriber silently and as a whole: without this, nothing would ever arrive."""
    import zenoh

    from .security.acl import INGRESS, role_rules
    from .security.identity import connecting_identity

    identity = connecting_identity(document)
    if identity is None:
        return None
    allowed = [expr for rule in role_rules(*identity) if rule.flow == INGRESS and "declare_subscriber" in rule.messages
               for expr in rule.key_exprs]
    if any(zenoh.KeyExpr(expr).includes(zenoh.KeyExpr(key)) for expr in allowed):
        return None
    return (f"{':'.join(identity)} may subscribe to {', '.join(allowed) or 'nothing'}; the router refuses "
            f"{key} as a whole (docs/security.md)")


def open_checked(connect: str | None, zenoh_config, keys: list[str]):
    """(a client session as the settings say, {key: why} for each key its certificate may not subscribe to)."""
    from .settings import load_settings
    from .zenoh_config import config_document, open_document

    settings = load_settings(router_endpoint=connect, zenoh_config=zenoh_config)
    document = config_document("client", connect=settings.connect_endpoints,
                               connect_timeout_s=settings.connect_timeout_s, config_file=settings.zenoh_config)
    refusals = {key: why for key in keys if (why := refused_subscription(document, key))}
    return open_document(document, settings.zenoh_config), refusals


def warn(text: str) -> None:
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True).print(f"[bold yellow]warning:[/] {escape(text)}", highlight=False, soft_wrap=True)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM: the command ends cleanly, exit code 0. Also makes stdout
    write what its encoding cannot as escapes: a payload's text must not end the command either."""
    if hasattr(sys.stdout, "reconfigure"):
        sys.stdout.reconfigure(errors="backslashreplace")
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


def sample_bytes(sample) -> tuple[bytes, bytes | None, int]:
    """(payload, attachment, size) of a sample; a payload beyond MAX_ANY_BYTES is not copied out."""
    size = len(sample.payload)
    payload = sample.payload.to_bytes() if size <= MAX_ANY_BYTES else b""
    attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
    if attachment is not None and len(attachment) > MAX_ANY_BYTES:
        attachment = b""
    return payload, attachment, size


def echo(
    key: Annotated[str, typer.Argument(help="a key expression under tendril/**, e.g. tendril/tendril-1/state, "
                                            "'tendril/*/camera', 'tendril/learner/runs/*/status'")],
    count: Annotated[int | None, typer.Option("--count", min=1, help="stop after this many messages")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object per line instead of text")] = False,
    connect: Connect = None,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Print every message put on KEY, decoded, one line each, until Ctrl-C (or --count)."""
    key = check_tendril_key(key)
    session, refusals = open_checked(connect, zenoh_config, [key])
    for why in refusals.values():  # the router may run other rules than ours: a warning, not a refusal
        warn(why)
    lines: queue.Queue[str] = queue.Queue(LINES_WAITING)
    dropped = [0]
    form = json_line if as_json else text_line

    def on_sample(sample) -> None:  # zenoh's thread: decode and hand over, never block or raise
        when, where = time.time(), str(sample.key_expr)
        try:
            payload, attachment, size = sample_bytes(sample)
            decoded = decode(where, payload, attachment)
            if size != len(payload):
                decoded = Decoded("bad", size, {}, problem=f"more than {MAX_ANY_BYTES} bytes; not read")
            line = form(where, when, decoded)
        except Exception as exc:  # noqa: BLE001 - a message must never end the command; say so and go on
            line = form(where, when, Decoded("bad", -1, {}, problem=f"unreadable sample ({type(exc).__name__})"))
        try:
            lines.put_nowait(line)
        except queue.Full:
            dropped[0] += 1

    stop = stop_on_signals()
    subscriber = session.declare_subscriber(key, on_sample)
    print(f"echo: listening on {key}; Ctrl-C ends", file=sys.stderr, flush=True)  # stdout stays the messages'
    printed = reported = 0
    try:
        while not stop.is_set() and (count is None or printed < count):
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            if dropped[0] != reported:  # said before the next line, so the gap shows where it was
                print(f"... {dropped[0] - reported} message(s) dropped: printing could not keep up", flush=True)
                reported = dropped[0]
            print(line, flush=True)
            printed += 1
    except BrokenPipeError:  # `tendril echo ... | head`: the reader is gone, which is not an error
        sys.stdout = open("/dev/null", "w")  # noqa: SIM115 - so the interpreter's last flush stays quiet
    finally:
        subscriber.undeclare()
        session.close()


def register(app: typer.Typer) -> None:
    app.command("echo", help="Print every message on a Tendril key expression, decoded (like `ros2 topic echo`).")(echo)
