"""Algorithm 1 against a robot over Zenoh: one execution, tolerant of delay, loss and restarts.

The agent (core/qac.py) decides; this module only carries its actions to the
robot and the robot's images back. What makes the result independent of the
link:
- every command is retransmitted until answered, and the robot applies each
  (run, seq) at most once, so loss and duplicates cost time, never a move;
- replies are matched by (run, seq); stale, duplicated and reordered ones are
  dropped by the client;
- the agent's random numbers come from its own stream, consumed once per
  action, so timing never changes what it draws;
- after any interruption (the robot restarted, the learner resumed from a
  checkpoint) the robot is first sent to the agent's state, and the pending
  action is sent again under a fresh command id: transitions are
  deterministic, so the agent observes the same outcome, once.
"""

from __future__ import annotations

import base64
import functools
import logging
import threading
import time
from dataclasses import dataclass

import zenoh

from tendril.core.features import image_features
from tendril.core.motion import step_key
from tendril.core.qac import QAC, Convergence, execution_rng
from tendril.core.scenario import Scenario, Segmentation
from tendril.errors import InputError
from tendril.link import LinkSettings
from tendril.robot_client import CommandFailed, NoReply, RobotClient, StepReply, check_camera_png, decode_png

from .record import AgentRecord, ExecutionRecord

log = logging.getLogger("tendril.learner")


def retransmit_after(link: LinkSettings, work_s: float = 0.25) -> float:
    """A retransmission timeout from the link: the round trip, four jitters, and room for the
    robot's work on a busy machine (a retransmission too early costs only a duplicate)."""
    return 2 * link.delay_ms / 1000 + 4 * link.jitter_ms / 1000 + work_s


@functools.lru_cache(maxsize=4096)
def png_features(png: bytes, segmentation: Segmentation) -> tuple[float, float]:
    """Eq. 7 of a camera PNG; a static scene sends the same bytes again, so decoding once is enough."""
    return image_features(decode_png(png), segmentation)


ROBOT_WAIT_S = 600.0  # how long a run waits for a robot that stopped answering before it fails


class Cancelled(Exception):
    """The run was cancelled while this execution was under way."""


@dataclass
class ExecutionSpec:
    """One execution of a run: its index (its random stream) and start state."""

    index: int
    start_state: int


class RemoteExecution:
    """One execution driven through a RobotClient; ``agent`` and ``history`` are its progress."""

    def __init__(self, session, robot: str, scenario: Scenario, seed: int, spec: ExecutionSpec, run_id: str,
                 incarnation: int, link: LinkSettings, iterations: int, theta0=None,
                 saved: ExecutionRecord | None = None, stop: threading.Event | None = None, attempts: int = 4,
                 convergence: tuple[int, float] | None = None):
        self.scenario, self.spec, self.seed, self.iterations = scenario, spec, seed, iterations
        self.learning = scenario.learning.model_copy(update={"iterations": iterations})
        self.lattice = scenario.lattice()
        self.robot = robot
        self.theta0 = theta0
        self.convergence = convergence
        self.stop = stop or threading.Event()
        # A fresh command id space per incarnation: replies to commands sent
        # before a restart can never be mistaken for answers to new ones.
        self.client = RobotClient(session, robot, run=f"{run_id}.e{spec.index}.i{incarnation}",
                                  retransmit_s=retransmit_after(link, self._work_s), attempts=attempts)
        self.agent: QAC | None = None
        self.history: list[list[float]] = []
        self.snapshot: ExecutionRecord | None = None  # the latest consistent record(), taken by the owning thread
        self.snapshot_at = 0.0
        self.images: dict[str, str] = {}  # state -> base64 PNG of its first view: the policy's thumbnails
        if saved is not None:
            self.agent = QAC.from_dict(self.lattice, self.learning, saved.final.to_dict())
            self.history = list(saved.history)  # its own: the saved record stays as it was read
            self.images = dict(saved.images)

    def record(self) -> ExecutionRecord:
        """The execution as it stands, to checkpoint (a copy: later steps leave it as it is)."""
        return ExecutionRecord(index=self.spec.index, start_state=self.spec.start_state, robot=self.robot,
                               agent=AgentRecord.of(self.agent) if self.agent else None, history=list(self.history),
                               images=dict(self.images), done=self.done)

    @property
    def done(self) -> bool:
        return self.agent is not None and self.agent.done

    def run(self, on_step=None) -> QAC:
        """Run to the end (or until ``stop``); ``on_step(self)`` after each iteration."""
        try:  # time resends by this robot's own link, which may differ from the others'
            self.client.retransmit_s = retransmit_after(self.client.info(timeout_s=5.0).link, self._work_s)
        except NoReply:
            pass  # the first command's wait for the robot will say so
        if self.agent is None:
            self._start()
        else:
            self._command("goto", state=self.agent.state)  # resume: the robot may be anywhere
        while not self.agent.done:
            if self.stop.is_set():
                raise Cancelled(self.spec.index)
            reply = self._command("step", action=self.agent.action, **self._draw())
            i_avg, s_obj, centre = self._features(reply)
            self.agent.observe(reply.meta.state, reply.meta.valid, i_avg, s_obj, centre)
            self.history.append(self.agent.theta.tolist())
            if on_step is not None:
                on_step(self)
        return self.agent

    def close(self) -> None:
        self.client.close()

    def _start(self) -> None:
        reply = self._command("reset", state=self.spec.start_state)
        i_avg, s_obj, centre = self._features(reply)
        self.agent = QAC.start(self.lattice, self.learning, execution_rng(self.seed, self.spec.index),
                               self.spec.start_state, i_avg, s_obj, theta0=self.theta0,
                               convergence=Convergence(*self.convergence) if self.convergence else None,
                               centre=centre)
        self.history = [self.agent.theta.tolist()]

    @property
    def _work_s(self) -> float:
        """The robot's time for a step: the default allowance plus the scenario's move duration."""
        return 0.25 + self.scenario.motion.duration_s

    def _draw(self) -> dict:
        """With uncertain motion, the step's draw key (core/motion.py): fixed by (seed, execution, iteration),
        so a resent or resumed step meets the same outcome, as the offline trainer's MotionEnv does."""
        if not self.scenario.motion.uncertain:
            return {}  # the command stays what it always was
        return {"draw": step_key(self.seed, self.spec.index, self.agent.iteration)}

    def _features(self, reply: StepReply) -> tuple[float, float, float | None]:
        """(I_avg, S_obj) from the picture, and the robot's centre distance C when the run learns dC."""
        camera = self.scenario.camera
        check_camera_png(reply.png, camera.width, camera.height)  # before decoding, or keeping, a byte of it
        centre = reply.meta.centre_distance if self.learning.centring else None
        if self.learning.centring and centre is None:
            raise RuntimeError(f"robot {self.robot} sends no centre_distance, which learning.features 'dC' needs: "
                               "serve a scenario whose learning.features names 'dC' (e.g. tendril sim --scenario "
                               "planar-centring)")
        name = self.lattice.state_name(reply.meta.state)
        if name not in self.images:
            self.images[name] = base64.b64encode(reply.png).decode()
        return (*png_features(reply.png, self.scenario.segmentation), centre)

    def _command(self, op: str, **fields) -> StepReply:
        """Send until answered; when the robot stops answering, wait for it and resynchronise."""
        while True:
            try:
                return self.client.submit(op, **fields).result()
            except NoReply:
                self._wait_for_robot()
                if op == "step":  # the robot may have restarted anywhere: put it back first
                    self._command("goto", state=self.agent.state)
            except CommandFailed as exc:
                if exc.code == "unsynchronised" and op == "step":
                    # the robot restarted, or another run moved it: it applied nothing; put it back
                    log.warning("robot %s lost track of this run; resynchronising at state %s", self.robot,
                                self.agent.state)
                    self._command("goto", state=self.agent.state)
                    continue
                raise RuntimeError(f"robot {self.robot} refused {op} {fields}: {exc}") from None

    def _wait_for_robot(self) -> None:
        log.warning("robot %s is not answering; waiting for it to come back", self.robot)
        deadline = time.monotonic() + ROBOT_WAIT_S
        while not self.stop.is_set():
            if time.monotonic() > deadline:
                raise RuntimeError(f"robot {self.robot} did not come back within {ROBOT_WAIT_S:.0f} s; the run is "
                                   "checkpointed: start it again with the same run id to resume")
            try:
                info = self.client.info(timeout_s=1.0)
                # the robot's link may have changed while it was away: time resends by the new one
                self.client.retransmit_s = retransmit_after(info.link, self._work_s)
                log.info("robot %s is back; resynchronising at state %s", self.robot,
                            None if self.agent is None else self.agent.state)
                return
            except (NoReply, InputError, zenoh.ZError):  # not back yet
                time.sleep(0.5)
        raise Cancelled(self.spec.index)
