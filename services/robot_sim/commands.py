"""Applying commands to a scene: validation, the move rules, at-most-once replies.

No networking here: ``CommandHandler.handle`` takes the raw bytes of one
command and returns the reply to send, so the rules of docs/protocol.md can be
tested without Zenoh.
"""

from __future__ import annotations

import json
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from pydantic import TypeAdapter, ValidationError

from tendril.core.features import centre_distance
from tendril.core.motion import motion_uniforms
from tendril.errors import describe_briefly
from tendril.wire import MAX_COMMAND_BYTES, Command, ErrorReply, MoveOutcome, Reason, ReplyMeta, RunId, Seq

if TYPE_CHECKING:
    from .scene import TendrilScene

# Replies kept for duplicates: enough for minutes of retransmissions at the
# gateway's round trip, bounded in bytes too since large cameras give large PNGs.
REPLY_CACHE_ENTRIES = 1024
REPLY_CACHE_BYTES = 64 * 1024 * 1024

# An error text names what is wrong; beyond this it would only repeat a hostile
# command's many bad fields back at a multiple of its size.
MAX_ERROR_CHARS = 1024

# A refused command's run and seq are echoed only when a valid command could carry them.
_RUN = TypeAdapter(RunId)
_SEQ = TypeAdapter(Seq)

# All scenes of a process render through one Vulkan device; SAPIEN does not
# document concurrent submissions from several threads as safe, so robots
# take turns at the renderer (physics checks still run side by side).
RENDER_LOCK = threading.Lock()


@dataclass(frozen=True)
class Reply:
    """What to send back: the metadata on ``state`` and, unless it is an error, the PNG on ``camera``."""

    meta_json: bytes  # ReplyMeta or ErrorReply JSON; also the camera attachment
    png: bytes | None

    @property
    def size(self) -> int:
        return len(self.meta_json) + len(self.png or b"")


class CommandRefused(ValueError):
    """A command that cannot be read or names something out of range."""

    def __init__(self, message: str, run: str | None = None, seq: int | None = None) -> None:
        if len(message) > MAX_ERROR_CHARS:
            message = f"{message[:MAX_ERROR_CHARS]}... ({len(message) - MAX_ERROR_CHARS} more characters)"
        super().__init__(message)
        self.run, self.seq = run, seq


def check_size(size: int) -> None:
    """CommandRefused for a command of ``size`` bytes beyond MAX_COMMAND_BYTES: it is never parsed."""
    if size > MAX_COMMAND_BYTES:
        raise CommandRefused(f"command is {size} bytes, more than the limit of {MAX_COMMAND_BYTES}")


def _echoable(adapter: TypeAdapter, value: object) -> object | None:
    """``value`` if it is valid for the field, else None: replies repeat nothing out of range."""
    try:
        return adapter.validate_python(value)
    except ValidationError:
        return None


class CommandHandler:
    """One robot's command rules over its scene. Not thread-safe: one caller at a time."""

    def __init__(self, scene: TendrilScene, clock: Callable[[], float] = time.time,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.scene = scene
        self.lattice = scene.lattice
        self.clock = clock
        self.sleep = sleep  # a move takes motion.duration_s (tests pass a recorder)
        motion = scene.scenario.motion
        # steps that carry no draw key (a hand-driven robot) draw from the robot's own seeded stream
        self._own_draws = np.random.Generator(np.random.PCG64(np.random.SeedSequence([motion.seed])))
        self._replies: OrderedDict[tuple[str, int], Reply] = OrderedDict()
        self._owner: str | None = None  # the run whose reset or goto placed the robot last
        self._cached_bytes = 0

    def handle(self, raw: bytes) -> Reply:
        """The reply to one command, applying it unless its (run, seq) was applied before."""
        try:
            command = self.parse(raw)
        except CommandRefused as exc:
            return self.refusal(exc)
        key = (command.run, command.seq)
        if key in self._replies:
            return self._replies[key]
        if command.op == "step" and command.run != self._owner:
            # A step only means something from the state its sender put the robot in: after
            # a restart of either side, or another run's goto, it must resynchronise first.
            error = ErrorReply(run=command.run, seq=command.seq, state=self.scene.state, code="unsynchronised",
                               error=f"run {command.run!r} did not reset or goto this robot last; "
                                     "send goto (or reset) first", stamp=self.clock())
            return Reply(error.to_json(), None)
        before = self.scene.state
        valid, reason, outcome, target = self._apply(command)
        if outcome is not None and self.scene.scenario.motion.duration_s > 0:
            self.sleep(self.scene.scenario.motion.duration_s)  # the move takes time, failed or not
        meta = ReplyMeta(
            run=command.run, seq=command.seq, state=self.scene.state, valid=valid, reason=reason, stamp=self.clock(),
            motion=outcome, target=target,
        )
        try:
            with RENDER_LOCK:
                image = self.scene.render()
            if self.scene.scenario.learning.centring:  # the centring feature's cue, measured where S_obj's is
                centre = centre_distance(image, self.scene.scenario.segmentation)
                meta = meta.model_copy(update={"centre_distance": centre})
            reply = Reply(meta.to_json(), encode_png(image))
        except Exception:
            self.scene.set_state(before)  # no reply, no move: a retransmission must find the robot unmoved
            raise
        if command.op != "step" and valid:
            self._owner = command.run
        self._remember(key, reply)
        return reply

    def refusal(self, exc: CommandRefused) -> Reply:
        """The error reply to a refused command. It only reads the robot's state, so any thread may call it."""
        error = ErrorReply(run=exc.run, seq=exc.seq, state=self.scene.state, error=str(exc), stamp=self.clock())
        return Reply(error.to_json(), None)

    def parse(self, raw: bytes) -> Command:
        """The command in ``raw``, or CommandRefused with whatever valid (run, seq) could be read."""
        check_size(len(raw))
        try:
            data = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise CommandRefused("command is not UTF-8 text") from None
        except json.JSONDecodeError as exc:
            raise CommandRefused(f"command is not JSON: {exc.msg} at column {exc.colno}") from None
        except RecursionError:
            raise CommandRefused("command is nested too deeply") from None
        if not isinstance(data, dict):
            raise CommandRefused(f"command must be a JSON object, got {type(data).__name__}")
        run, seq = _echoable(_RUN, data.get("run")), _echoable(_SEQ, data.get("seq"))
        try:
            command = Command.model_validate(data)
        except ValidationError as exc:
            raise CommandRefused(f"invalid command: {describe_briefly(exc)}", run, seq) from None
        if command.action is not None and not 0 <= command.action < self.lattice.n_actions:
            raise CommandRefused(f"action {command.action} is outside 0..{self.lattice.n_actions - 1}", run, seq)
        if command.state is not None and not 0 <= command.state < self.lattice.n_states:
            raise CommandRefused(f"state {command.state} is outside 0..{self.lattice.n_states - 1}", run, seq)
        return command

    def _apply(self, command: Command) -> tuple[bool, Reason | None, MoveOutcome | None, int | None]:
        """Move the robot if the command allows it; (valid, reason it was refused, motion outcome, target)."""
        if command.op == "step":
            return self.scene.move(command.action, self._uniforms(command))
        # reset and goto teleport: only a virtually forbidden state is refused; no motion model
        if self.scene.forbidden(command.state):
            return False, "virtual", None, None
        self.scene.set_state(command.state)
        return True, None, None, None

    def _uniforms(self, command: Command) -> tuple[float, float] | None:
        """The step's two motion draws: from its key when it carries one, else from the robot's own stream."""
        motion = self.scene.scenario.motion
        if not motion.uncertain:
            return None
        if command.draw is not None:
            return motion_uniforms(motion.seed, command.draw)
        u_outcome, u_landing = self._own_draws.random(2)
        return float(u_outcome), float(u_landing)

    def _remember(self, key: tuple[str, int], reply: Reply) -> None:
        self._replies[key] = reply
        self._cached_bytes += reply.size
        while len(self._replies) > REPLY_CACHE_ENTRIES or self._cached_bytes > REPLY_CACHE_BYTES:
            _, dropped = self._replies.popitem(last=False)
            self._cached_bytes -= dropped.size


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG of an RGB image (OpenCV writes BGR, hence the swap)."""
    ok, buffer = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError("OpenCV could not encode the camera image as PNG")
    return buffer.tobytes()
