"""The learner's side of the wire: send commands, await their replies, retransmit the lost.

A command is retransmitted unchanged (same run and seq) until its camera reply
arrives, so loss on the link costs time, never a second move: the robot
applies each (run, seq) at most once and answers a duplicate with the reply
it sent the first time. Replies are matched to commands by (run, seq), so many
commands (of one robot or of several clients sharing a session) can be in
flight at once.
"""

from __future__ import annotations

import itertools
import threading
import uuid
from concurrent.futures import Future
from dataclasses import dataclass
from functools import partial

import cv2
import numpy as np
import zenoh
from pydantic import ValidationError

from tendril.core.scenario import Scenario
from .errors import InputError
from .link import LinkChange, LinkSettings, Scheduler
from .wire import (
    ALL_ROBOTS_INFO,
    DEFAULT_ROBOT_ID,
    MAX_COMMAND_BYTES,
    Command,
    ErrorReply,
    Op,
    ReplyMeta,
    RobotInfo,
    parse_bounded,
    parse_state_message,
    robot_keys,
)


class CommandFailed(RuntimeError):
    """The robot answered the command with an error; ``code`` says which kind (wire.ErrorReply)."""

    def __init__(self, message: str, code: str = "invalid") -> None:
        super().__init__(message)
        self.code = code


class NoReply(TimeoutError):
    """No reply came for a command, nor for any of its retransmissions."""


@dataclass(frozen=True)
class StepReply:
    """The robot's answer to one command: its outcome and the tip camera's PNG."""

    meta: ReplyMeta
    png: bytes

    def image(self) -> np.ndarray:
        """The camera image as an (H, W, 3) uint8 RGB array."""
        return decode_png(self.png)


def decode_png(png: bytes) -> np.ndarray:
    """A camera PNG as an (H, W, 3) uint8 RGB array (OpenCV decodes to BGR, hence the swap).
    Check it with check_camera_png first when it came over the wire."""
    bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("camera payload is not a decodable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# A robot's info carries its scenario (at most a scenario file's 1 MB) and its lattice's state names.
MAX_INFO_BYTES = 4_000_000
MAX_ERROR_CHARS = 500  # of a robot's error reply, as it is passed on


def parse_robot_info(data: bytes) -> RobotInfo:
    """An answer of ``tendril/<robot>/info``, its size checked first; InputError says what is wrong."""
    return parse_bounded(RobotInfo, data, MAX_INFO_BYTES, "robot info")


def check_camera_png(png: bytes, width: int, height: int) -> None:
    """ValueError unless ``png`` is a PNG of exactly width x height within a size bound, read from
    its header before a pixel is decoded: a PNG of a few kilobytes can declare gigapixels."""
    # an 8-bit RGB picture cannot compress to more than its raw size plus the format's overhead
    if len(png) > 3 * width * height + 64 * 1024:
        raise ValueError(f"camera payload is {len(png)} bytes, too large for a {width}x{height} picture")
    if len(png) < 24 or png[:8] != PNG_SIGNATURE or png[12:16] != b"IHDR":
        raise ValueError("camera payload is not a PNG")
    declared = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    if declared != (width, height):
        raise ValueError(f"camera payload is {declared[0]}x{declared[1]}, the scenario's camera {width}x{height}")


@dataclass
class _Pending:
    payload: bytes
    future: Future[StepReply]
    sends_left: int


class RobotClient:
    """Commands to one robot over an open session, each retried until answered.

    ``retransmit_s`` should exceed the round trip (for the gateway profile,
    2 x 1.3 s plus jitter: about 3 s); a command is sent at most ``attempts``
    times before its future fails with NoReply. Give a fresh ``run`` (the
    default) per learning run; a restarted learner that reuses its run must go
    on from a ``first_seq`` beyond those it used, or it gets the old replies.
    """

    def __init__(
        self,
        session: zenoh.Session,
        robot: str = DEFAULT_ROBOT_ID,
        *,
        run: str | None = None,
        first_seq: int = 0,
        retransmit_s: float = 1.0,
        attempts: int = 5,
    ) -> None:
        if retransmit_s <= 0 or attempts < 1:
            raise InputError("retransmit_s must be positive and attempts at least 1")
        self.session = session
        self.keys = robot_keys(robot)
        self.run = run or uuid.uuid4().hex
        self.retransmit_s = retransmit_s
        self.attempts = attempts
        self._seqs = itertools.count(first_seq)
        self._pending: dict[int, _Pending] = {}
        self._lock = threading.Lock()
        self._timers = Scheduler(name=f"retransmit-{robot}")
        self._commands = session.declare_publisher(self.keys.cmd, encoding=zenoh.Encoding.APPLICATION_JSON,
                                                   congestion_control=zenoh.CongestionControl.BLOCK)
        self._subscribers = [
            session.declare_subscriber(self.keys.camera, self._on_camera),
            session.declare_subscriber(self.keys.state, self._on_state),
        ]

    def submit(self, op: Op, *, action: int | None = None, state: int | None = None,
               draw: int | None = None) -> Future[StepReply]:
        """Send a command with the next seq; the future gives its StepReply (or CommandFailed, NoReply).
        ``draw``: a step's key for a simulated robot's motion model (wire.Command)."""
        command = Command(run=self.run, seq=next(self._seqs), op=op, action=action, state=state, draw=draw)
        with self._lock:
            self._pending[command.seq] = _Pending(command.to_json(), Future(), self.attempts)
            future = self._pending[command.seq].future
        self._transmit(command.seq)
        return future

    def reset(self, state: int) -> StepReply:
        return self.submit("reset", state=state).result()

    def step(self, action: int) -> StepReply:
        return self.submit("step", action=action).result()

    def goto(self, state: int) -> StepReply:
        return self.submit("goto", state=state).result()

    def info(self, timeout_s: float = 5.0) -> RobotInfo:
        """The robot's RobotInfo (scenario, lattice, link, current state)."""
        return parse_robot_info(self._query(self.keys.info, None, timeout_s))

    def link(self, change: LinkChange | None = None, timeout_s: float = 5.0) -> LinkSettings:
        """The robot's link settings, after applying ``change`` if given (InputError if refused)."""
        payload = change.to_json() if change is not None else None
        reply = self._query(self.keys.link, payload, timeout_s)
        return parse_bounded(LinkSettings, reply, MAX_COMMAND_BYTES, "link reply")

    def close(self) -> None:
        """Stop listening; commands still waiting fail with NoReply."""
        self._timers.close()  # first: a resend due now must not find the publisher gone
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._commands.undeclare()
        with self._lock:
            waiting, self._pending = list(self._pending.values()), {}
        for pending in waiting:
            pending.future.set_exception(NoReply("the client was closed"))

    def __enter__(self) -> RobotClient:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _transmit(self, seq: int) -> None:
        """Send (again) unless answered; when no attempts are left, fail the future."""
        with self._lock:
            pending = self._pending.get(seq)
            if pending is None:
                return
            pending.sends_left -= 1
            if pending.sends_left < 0:
                del self._pending[seq]
        if pending.sends_left < 0:
            pending.future.set_exception(
                NoReply(f"no reply from {self.keys.robot} to seq {seq} after {self.attempts} sends")
            )
            return
        self._commands.put(pending.payload)
        self._timers.call_later(self.retransmit_s, partial(self._transmit, seq))

    def _take(self, run: str | None, seq: int | None) -> _Pending | None:
        """The command a reply answers, if it is ours and still waiting (duplicates find none)."""
        if run != self.run or seq is None:
            return None
        with self._lock:
            return self._pending.pop(seq, None)

    def _on_camera(self, sample: zenoh.Sample) -> None:
        meta = _read_meta(sample.attachment.to_bytes() if sample.attachment is not None else b"")
        if isinstance(meta, ReplyMeta) and (pending := self._take(meta.run, meta.seq)):
            pending.future.set_result(StepReply(meta, sample.payload.to_bytes()))

    def _on_state(self, sample: zenoh.Sample) -> None:
        # valid outcomes are taken from the camera, which carries the image too
        message = _read_meta(sample.payload.to_bytes())
        if isinstance(message, ErrorReply) and (pending := self._take(message.run, message.seq)):
            pending.future.set_exception(CommandFailed(message.error, message.code))

    def _query(self, key: str, payload: bytes | None, timeout_s: float) -> bytes:
        return _ask(self.session, key, payload, timeout_s)


def _ask(session: zenoh.Session, key: str, payload: bytes | None, timeout_s: float) -> bytes:
    """The first answer to a query: its payload, InputError for an error reply, NoReply for none."""
    for reply in session.get(key, payload=payload, timeout=timeout_s):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
        # an error reply ends up in logs and in a run's error: a bounded excerpt of it
        raise InputError(reply.err.payload.to_bytes()[:MAX_ERROR_CHARS].decode(errors="replace"))
    raise NoReply(f"no answer on {key} within {timeout_s} s")


def discover_robots(session: zenoh.Session, timeout_s: float = 2.0) -> list[RobotInfo]:
    """Every robot that answers on ``tendril/*/info`` within the timeout, sorted by id."""
    found = {}
    for reply in session.get(ALL_ROBOTS_INFO, timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            info = parse_robot_info(reply.ok.payload.to_bytes())
        except InputError:
            continue  # not a robot of ours, or not a sane one
        if str(reply.ok.key_expr) != robot_keys(info.robot).info:
            continue  # a robot answering for another: access control binds keys, not payloads
        found[info.robot] = info
    return [found[k] for k in sorted(found)]


def serving_robots(session, scenario: Scenario) -> list[str]:
    """The ids of the robots that serve this scenario's lattice (a run that names none uses them all)."""
    want = scenario.lattice().describe()
    robots = [info.robot for info in discover_robots(session) if info.lattice == want]
    if not robots:
        raise InputError(f"no robot serving scenario {scenario.name!r} answers on tendril/*/info")
    return robots


def check_robots(session, robots: list[str], scenario: Scenario, timeout_s: float = 10.0) -> LinkSettings:
    """Ask every robot who it is; refuse robots with another lattice. Returns the first robot's link."""
    return next(iter(robot_links(session, robots, scenario, timeout_s).values()), None)


def robot_links(session, robots: list[str], scenario: Scenario, timeout_s: float = 10.0) -> dict[str, LinkSettings]:
    """Ask every robot who it is; refuse robots with another lattice. Each robot's link, in ``robots``' order."""
    want = scenario.lattice().describe()
    links: dict[str, LinkSettings] = {}
    for robot in robots:
        client = RobotClient(session, robot)
        try:
            info = client.info(timeout_s=timeout_s)
        except NoReply:
            raise InputError(f"robot {robot!r} does not answer on its info key; is `tendril sim --robot {robot}` "
                             "running and connected to the same router?") from None
        finally:
            client.close()
        if info.lattice != want:
            raise InputError(f"robot {robot!r} serves scenario {info.scenario.name!r}, whose lattice differs "
                             f"from scenario {scenario.name!r}'s")
        links[robot] = info.link
    return links


def set_link_profile(session, robots: list[str], profile: str, timeout_s: float = 10.0) -> LinkSettings:
    """Set each robot's link to a named profile, by a LinkChange query on its ``tendril/<robot>/link``
    (access control lets operators and the gateway ask it, not learners), answered with the new link.
    Only that query is sent, no command nor subscription, so a session that may do nothing else can
    call it. Returns the first robot's new link; InputError names a robot that refused the change or
    did not answer."""
    change = LinkChange(profile=profile).to_json()
    link = None
    for robot in robots:
        key = robot_keys(robot).link
        try:
            now = parse_bounded(LinkSettings, _ask(session, key, change, timeout_s), MAX_COMMAND_BYTES, "link reply")
        except NoReply:
            raise InputError(f"robot {robot!r} does not answer on {key}, so its link cannot be set to "
                             f"{profile!r}: is it running, and may this identity query tendril/*/link "
                             "(docs/security.md)?") from None
        except (InputError, ValidationError) as exc:
            raise InputError(f"robot {robot!r} refused link profile {profile!r}: {exc}") from None
        link = link or now
    return link


def _read_meta(data: bytes) -> ReplyMeta | ErrorReply | None:
    """A state message, or None for anything unreadable (not every publisher is a robot)."""
    try:
        return parse_state_message(data)
    except (ValueError, ValidationError, TypeError):
        return None
