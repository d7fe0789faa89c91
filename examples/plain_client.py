"""Drive a Tendril robot with plain zenoh-python, written from docs/protocol.md alone.

No project imports: only zenoh, OpenCV and numpy. It queries the robot's
info, resets it to the middle of its lattice, steps the given actions and
prints what comes back. Lost messages are retransmitted with the same
(run, seq), which the robot applies at most once.

    python examples/plain_client.py --connect tcp/127.0.0.1:7447 --robot tendril-1 --actions 5,5,0,1
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import time
import uuid

import cv2
import numpy as np
import zenoh


def open_client(endpoint: str) -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def query_info(session: zenoh.Session, robot: str, timeout_s: float) -> dict:
    for reply in session.get(f"tendril/{robot}/info", timeout=timeout_s):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    sys.exit(f"no answer from tendril/{robot}/info: is `tendril sim --robot {robot}` running?")


class Robot:
    """Sends commands and waits for the camera reply with the same (run, seq)."""

    def __init__(self, session: zenoh.Session, robot: str, retransmit_s: float, attempts: int):
        self.session, self.robot = session, robot
        self.retransmit_s, self.attempts = retransmit_s, attempts
        self.run, self.seq = uuid.uuid4().hex, 0
        self.replies: queue.Queue = queue.Queue()
        # camera: PNG with the metadata as attachment; state: the metadata, or an error
        self.camera = session.declare_subscriber(f"tendril/{robot}/camera", self._on_camera)
        self.state = session.declare_subscriber(f"tendril/{robot}/state", self._on_state)

    def _on_camera(self, sample: zenoh.Sample) -> None:
        if sample.attachment is not None:
            self.replies.put((json.loads(sample.attachment.to_bytes()), sample.payload.to_bytes()))

    def _on_state(self, sample: zenoh.Sample) -> None:
        message = json.loads(sample.payload.to_bytes())
        if "error" in message:
            self.replies.put((message, None))

    def send(self, op: str, **fields: int) -> tuple[dict, np.ndarray]:
        self.seq += 1
        command = json.dumps({"run": self.run, "seq": self.seq, "op": op, **fields})
        for _ in range(self.attempts):
            self.session.put(f"tendril/{self.robot}/cmd", command)
            deadline = time.monotonic() + self.retransmit_s
            while (left := deadline - time.monotonic()) > 0:
                try:
                    meta, png = self.replies.get(timeout=left)
                except queue.Empty:
                    break
                if (meta.get("run"), meta.get("seq")) != (self.run, self.seq):
                    continue  # a duplicate or somebody else's reply
                if png is None:
                    sys.exit(f"robot refused {command}: {meta['error']}")
                image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)  # BGR
                return meta, image
        sys.exit(f"no reply to {command} after {self.attempts} attempts")


def describe(meta: dict, image: np.ndarray) -> str:
    outcome = "valid=true" if meta["valid"] else f"valid=false reason={meta['reason']}"
    height, width, channels = image.shape
    return f"state={meta['state']} {outcome} image={width}x{height}x{channels} mean={image.mean():.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="router endpoint")
    parser.add_argument("--robot", default="tendril-1")
    parser.add_argument("--actions", default=None, help="comma-separated action indices; default: each action once")
    parser.add_argument("--retransmit-s", type=float, default=1.0, help="resend after this long without a reply")
    parser.add_argument("--attempts", type=int, default=5)
    args = parser.parse_args()

    with open_client(args.connect) as session:
        info = query_info(session, args.robot, timeout_s=5.0)
        lattice = info["lattice"]
        print(
            f"info robot={info['robot']} scenario={info['scenario']['name']} states={lattice['n_states']}"
            f" actions={lattice['n_actions']} link={info['link']['profile']} version={info['version']}"
        )
        robot = Robot(session, args.robot, args.retransmit_s, args.attempts)
        # the middle of every DoF; states are numbered row-major over the DoF indices
        middle = int(np.ravel_multi_index([n // 2 for n in lattice["shape"]], lattice["shape"]))
        meta, image = robot.send("reset", state=middle)
        print(f"reset to={middle} {describe(meta, image)}")
        actions = [int(a) for a in args.actions.split(",")] if args.actions else range(lattice["n_actions"])
        for action in actions:
            meta, image = robot.send("step", action=action)
            print(f"step action={action} ({lattice['actions'][action]}) {describe(meta, image)}")


if __name__ == "__main__":
    main()
