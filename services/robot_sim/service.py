"""The robot simulation service: simulated robots on a Zenoh session, behind emulated links.

Per robot: commands arrive on ``tendril/<robot>/cmd``, are refused at once if
oversized, pass the inbound link and queue for the robot's worker thread, which
applies them to the scene; the replies (PNG on ``camera``, metadata on
``state``) pass the outbound link and are put. ``info`` and ``link`` are the
management plane: they answer at once, bypassing the emulated link, so the link
can always be inspected and changed. Every queue on the way is bounded, and what
is dropped for lack of room is counted in ``info``.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Sequence
from functools import partial

import zenoh

import tendril
from tendril.core.scenario import Scenario
from tendril.errors import InputError
from tendril.link import DropCounter, Link, LinkSettings, LinkStats, Scheduler, seeded_rng
from tendril.wire import (
    MAX_COMMAND_BYTES,
    ErrorReply,
    RobotInfo,
    parse_link_change,
    robot_keys,
)

from .commands import CommandHandler, CommandRefused, Reply, check_size
from .scene import TendrilScene

log = logging.getLogger(__name__)

# Commands delivered by the link and waiting for the robot to apply them (at most
# 4 MB of them). The robot applies hundreds a second, so only a flood fills it.
INBOX_COMMANDS = 1024


class RobotService:
    """One robot on a Zenoh session. Takes ownership of ``scene`` (closed with the service)."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        scene: TendrilScene,
        scenario: Scenario,
        link: LinkSettings,
        seed: int | None = None,
    ) -> None:
        self.keys = robot_keys(robot)
        self.scenario = scenario
        self.handler = CommandHandler(scene)
        self._scheduler = Scheduler(name=f"link-{robot}")
        self.inbound = Link(link, self._scheduler, seeded_rng(seed, robot, "inbound"), name=f"{robot} inbound")
        self.outbound = Link(link, self._scheduler, seeded_rng(seed, robot, "outbound"), name=f"{robot} outbound")
        self._inbox: queue.Queue[bytes | None] = queue.Queue(maxsize=INBOX_COMMANDS)
        self._inbox_dropped = DropCounter(f"{robot}: {INBOX_COMMANDS} commands already wait to be applied")
        self._worker = threading.Thread(target=self._serve, name=f"robot-{robot}", daemon=True)
        self._worker.start()
        # BLOCK: the emulated link is the only place messages may be lost, never a full queue
        self._camera = session.declare_publisher(self.keys.camera, encoding=zenoh.Encoding.IMAGE_PNG,
                                                 congestion_control=zenoh.CongestionControl.BLOCK)
        self._state = session.declare_publisher(self.keys.state, encoding=zenoh.Encoding.APPLICATION_JSON,
                                                congestion_control=zenoh.CongestionControl.BLOCK)
        self._inputs = [
            session.declare_subscriber(self.keys.cmd, self._on_command),
            session.declare_subscriber(self.keys.link, self._on_link_put),
            session.declare_queryable(self.keys.info, self._on_info),
            session.declare_queryable(self.keys.link, self._on_link_query),
        ]

    @property
    def link(self) -> LinkSettings:
        return self.inbound.settings

    def set_link(self, settings: LinkSettings) -> None:
        """Change both directions of the link; messages in flight keep their fate."""
        self.inbound.update(settings)
        self.outbound.update(settings)
        log.info("%s: link now %s", self.keys.robot, settings.model_dump())

    def info(self) -> RobotInfo:
        return RobotInfo(
            robot=self.keys.robot,
            version=tendril.__version__,
            scenario=self.scenario,
            lattice=self.handler.lattice.describe(),
            link=self.link,
            state=self.handler.scene.state,
            max_command_bytes=MAX_COMMAND_BYTES,
            link_stats={"inbound": self._inbound_stats(), "outbound": self.outbound.stats()},
        )

    def _inbound_stats(self) -> LinkStats:
        """The inbound link's counters; a command the full inbox turned away counts as dropped_full too."""
        stats = self.inbound.stats()
        return stats.model_copy(update={"dropped_full": stats.dropped_full + self._inbox_dropped.count})

    def close(self) -> None:
        """Stop taking input, finish the commands already queued, drop what is in flight."""
        for entity in self._inputs:
            entity.undeclare()
        self._inbox.put(None)  # blocks while the inbox is full: the worker is draining it
        self._worker.join()
        self._scheduler.close()
        self._camera.undeclare()
        self._state.undeclare()
        self.handler.scene.close()

    # --- data plane -----------------------------------------------------------

    def _on_command(self, sample: zenoh.Sample) -> None:
        size = len(sample.payload)
        try:
            check_size(size)  # before the link: an oversized payload is never copied, queued nor parsed
        except CommandRefused as exc:
            self._send(self.handler.refusal(exc))
            return
        self.inbound.send(partial(self._enqueue, sample.payload.to_bytes()), size)

    def _enqueue(self, raw: bytes) -> None:
        """Hand an arrived command to the worker; drop it (counted) when the robot is that far behind."""
        try:
            self._inbox.put_nowait(raw)
        except queue.Full:
            self._inbox_dropped.add()

    def _serve(self) -> None:
        while (raw := self._inbox.get()) is not None:
            try:
                reply = self.handler.handle(raw)
            except Exception:  # a scene failure on one command must not stop the robot
                log.exception("%s: command failed: %r", self.keys.robot, raw[:200])
                continue
            self._send(reply)

    def _send(self, reply: Reply) -> None:
        if reply.png is not None:
            self.outbound.send(partial(self._camera.put, reply.png, attachment=reply.meta_json), reply.size)
        self.outbound.send(partial(self._state.put, reply.meta_json), len(reply.meta_json))

    # --- management plane -----------------------------------------------------

    def _on_info(self, query: zenoh.Query) -> None:
        with query:
            query.reply(self.keys.info, self.info().to_json(), encoding=zenoh.Encoding.APPLICATION_JSON)

    def _on_link_query(self, query: zenoh.Query) -> None:
        """A query reads the link; a query with a LinkChange payload changes it first."""
        with query:
            if query.payload:
                try:
                    self.set_link(parse_link_change(query.payload.to_bytes()).apply(self.link))
                except InputError as exc:
                    query.reply_err(str(exc))
                    return
            query.reply(self.keys.link, self.link.to_json(), encoding=zenoh.Encoding.APPLICATION_JSON)

    def _on_link_put(self, sample: zenoh.Sample) -> None:
        """A put has no answer, so a bad change is reported as an error on ``state``."""
        try:
            self.set_link(parse_link_change(sample.payload.to_bytes()).apply(self.link))
        except InputError as exc:
            log.warning("%s: %s", self.keys.robot, exc)
            error = ErrorReply(state=self.handler.scene.state, error=str(exc), stamp=self.handler.clock())
            self._state.put(error.to_json())


class SimHost:
    """Several robots, each with its own scene, served from one process over one session."""

    def __init__(
        self,
        session: zenoh.Session,
        scenario: Scenario,
        robots: Sequence[str],
        link: LinkSettings,
        seed: int | None = None,
    ) -> None:
        self.robots: dict[str, RobotService] = {}
        try:
            for robot in robots:
                robot_keys(robot)  # a bad id fails before a scene is built for it
                scene = TendrilScene(scenario)
                try:
                    scene.render()  # pay the renderer's set-up now, not on the first command
                except BaseException:
                    scene.close()
                    raise
                self.robots[robot] = RobotService(session, robot, scene, scenario, link, seed)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for service in self.robots.values():
            service.close()
        self.robots.clear()

    def __enter__(self) -> SimHost:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
