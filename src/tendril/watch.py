"""`tendril watch --robot ID`: one robot live, a summary in the terminal and its camera in a browser.

What `rqt_image_view` is to ROS. The robot's state, the outcome of its last move, the last command
seen and the time to its reply, the message rate and its link; in a terminal the summary redraws
in place, elsewhere it is a plain line every few seconds. A local page (stdlib http.server, no
external scripts) shows the latest camera picture and asks for a new one about once a second.

Everything is bounded: only the latest picture is kept, and the commands waiting for their reply,
the reply times and the arrival times are capped. A picture is served only once it is a PNG of the
robot's camera size (read from its header, as the learner checks it).
"""

from __future__ import annotations

import html
import json
import statistics
import threading
import time
from collections import Counter, OrderedDict, deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Annotated

import typer

from .echo import Decoded, decode, open_checked, safe_text, sample_bytes, stop_on_signals, warn
from .errors import InputError, Unreachable
from .options import Connect, ZenohConfig

COMMANDS_KEPT = 1024  # commands waiting for a reply, to time it; beyond, the oldest is forgotten
LATENCIES_KEPT = 50
ARRIVALS_KEPT = 10_000  # so a rate above 2000 messages/s shows as 2000/s
RATE_WINDOW_S = 5.0
INFO_EVERY_S = 30.0  # a run may set the link at run time: info is asked again this often
LOOPBACK = ("127.0.0.1", "localhost", "::1")


class RobotView:
    """What is known of one robot: written by zenoh's threads, read by the terminal and the page."""

    def __init__(self, robot: str, info, hidden_commands: str | None) -> None:
        self.lock, self.robot = threading.Lock(), robot
        self.info, self.info_problem = info, None
        self.hidden_commands = hidden_commands  # why this identity sees no commands, or None
        self.reply = self.error = self.command = None
        self.reply_at = self.command_at = 0.0
        self.sent: OrderedDict[tuple[str, int], float] = OrderedDict()
        self.latencies: deque[float] = deque(maxlen=LATENCIES_KEPT)
        self.arrivals: deque[float] = deque(maxlen=ARRIVALS_KEPT)
        self.counts: Counter[str] = Counter()
        self.frame, self.frame_number, self.last_bad = None, 0, None

    def take(self, decoded: Decoded, png: bytes) -> None:
        from .robot_client import check_camera_png

        now = time.monotonic()
        camera = self.info.scenario.camera
        if decoded.kind == "camera":
            try:
                check_camera_png(png, camera.width, camera.height)
            except ValueError as exc:
                decoded = Decoded("bad", decoded.size, problem=str(exc))
        with self.lock:
            self.arrivals.append(now)
            self.counts[decoded.kind] += 1
            if decoded.kind == "bad":
                self.last_bad = decoded.problem
            elif decoded.kind == "command":
                self.command, self.command_at = decoded.message, now
                self.sent.setdefault((decoded.message.run, decoded.message.seq), now)  # a resend keeps the first
                while len(self.sent) > COMMANDS_KEPT:
                    self.sent.popitem(last=False)
            elif decoded.kind in ("camera", "reply", "error"):
                message = decoded.message
                if decoded.kind == "error":
                    self.error = message
                else:
                    self.reply, self.reply_at = message, now
                if decoded.kind == "camera":
                    self.frame, self.frame_number = png, self.frame_number + 1
                if (sent := self.sent.pop((message.run, message.seq), None)) is not None:
                    self.latencies.append(now - sent)

    def rows(self, url: str) -> list[tuple[str, str]]:
        """The summary as (label, value) rows, each value escaped: the terminal's table, or its plain line."""
        now = time.monotonic()
        with self.lock:
            info, info_problem, reply, error = self.info, self.info_problem, self.reply, self.error
            command, latencies, counts = self.command, list(self.latencies), dict(self.counts)
            frame, last_bad = self.frame_number, self.last_bad
            rate = sum(1 for t in self.arrivals if t > now - RATE_WINDOW_S) / RATE_WINDOW_S
            reply_age, command_age = now - self.reply_at, now - self.command_at
        link = info.link
        rows = [("robot", f"{self.robot}: scenario {safe_text(info.scenario.name)}, {info.lattice.get('n_states')} "
                          f"states, tendril {safe_text(info.version, 20)}"),
                ("link", f"{safe_text(link.profile, 40)}: delay {link.delay_ms:g} ms, jitter {link.jitter_ms:g} ms, "
                         f"loss {link.loss:.1%}, duplicate {link.duplicate:.1%}, reorder {link.reorder:.1%}"
                         + (f" ({info_problem})" if info_problem else "")),
                ("state", self.state_name(reply.state if reply else info.state)),
                ("last move", "no reply seen yet" if reply is None else
                 f"{outcome(reply)} (seq {reply.seq}, {reply_age:.1f} s ago)")]
        if error is not None:
            rows.append(("last error", f"{error.code}: {safe_text(error.error, 80)} (seq {error.seq})"))
        if command is not None:
            rows.append(("last command", f"{command.op} seq {command.seq} run {safe_text(command.run, 40)}, "
                                         f"{command_age:.1f} s ago"))
        else:
            rows.append(("last command", f"not visible: {self.hidden_commands}" if self.hidden_commands
                         else "none seen yet"))
        rows.append(("reply time", "n/a" if not latencies else
                     f"last {1000 * latencies[-1]:.1f} ms, median {1000 * statistics.median(latencies):.1f} ms "
                     f"of {len(latencies)}"))
        rows.append(("messages", f"{rate:.1f}/s; " + ", ".join(f"{counts.get(k, 0)} {k}" for k in
                                                              ("camera", "reply", "error", "command", "bad"))
                     + (f" (last bad: {safe_text(last_bad, 60)})" if last_bad else "")))
        rows.append(("camera", f"{url} (picture {frame})" if frame else f"{url} (no picture yet)"))
        return rows

    def state_name(self, state: int) -> str:
        names = self.info.lattice.get("states") or []
        name = names[state] if isinstance(names, list) and 0 <= state < len(names) else "?"
        return f"{safe_text(name, 20)} (index {state})"


def outcome(reply) -> str:
    return "valid" if reply.valid else f"refused: {reply.reason}"


def ask_info(session, robot: str, timeout_s: float):
    """The robot's RobotInfo from the one key it may answer on; Unreachable when nothing answers."""
    from .robot_client import parse_robot_info
    from .wire import robot_keys

    key, problem = robot_keys(robot).info, "nothing answers"
    for reply in session.get(key, timeout=timeout_s):
        if reply.ok is None or str(reply.ok.key_expr) != key:
            continue
        try:
            info = parse_robot_info(reply.ok.payload.to_bytes())
        except InputError as exc:  # someone answers, but not a robot of ours
            problem = safe_text(str(exc), 200)
            continue
        if info.robot == robot:  # access control binds keys, not payloads
            return info
        problem = f"the answer names robot {safe_text(info.robot, 64)!r}"
    raise Unreachable(f"robot {robot!r} does not answer on {key} within {timeout_s:g} s ({problem}); is "
                      f"`tendril sim --robot {robot}` running behind this router?")


PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>tendril watch {robot}</title>
<style>body{{font-family:sans-serif;background:#111;color:#ddd;margin:2em}}
img{{width:512px;height:auto;image-rendering:pixelated;border:1px solid #555;background:#222}}</style></head>
<body><h1>{robot}</h1><img id="camera" alt="no picture yet: the robot sends one after each command">
<p id="caption">waiting for a picture</p><script>
let shown = 0;
async function refresh() {{
  try {{
    const now = await (await fetch("/state.json", {{cache: "no-store"}})).json();
    document.getElementById("caption").textContent = now.caption;
    if (now.picture !== shown) {{
      document.getElementById("camera").src = "/frame.png?n=" + now.picture;
      shown = now.picture;
    }}
  }} catch (e) {{ document.getElementById("caption").textContent = "tendril watch has stopped"; }}
}}
setInterval(refresh, 1000); refresh();
</script></body></html>"""


def camera_server(view: RobotView, host: str, port: int) -> ThreadingHTTPServer:
    """The page, its latest picture (/frame.png) and its caption (/state.json), served from a thread."""
    page = PAGE.format(robot=html.escape(view.robot)).encode()

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            if host in LOOPBACK and self.headers.get("Host", "").rsplit(":", 1)[0].strip("[]") not in LOOPBACK:
                return self._send(421, b"this page answers on localhost only", "text/plain")  # DNS rebinding
            path = self.path.split("?", 1)[0]
            if path == "/":
                return self._send(200, page, "text/html; charset=utf-8")
            if path == "/state.json":
                with view.lock:
                    picture, reply = view.frame_number, view.reply
                caption = "waiting for a picture" if reply is None else \
                    f"state {view.state_name(reply.state)}, {outcome(reply)}, seq {reply.seq}"
                return self._send(200, json.dumps({"picture": picture, "caption": caption}).encode(),
                                  "application/json")
            if path == "/frame.png" and view.frame is not None:
                return self._send(200, view.frame, "image/png")
            return self._send(404, b"not here (no picture yet?)", "text/plain")

        def _send(self, status: int, body: bytes, kind: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *_args) -> None:  # a line per request would tear the terminal's summary
            pass

    try:
        server = ThreadingHTTPServer((host, port), Handler)
    except OSError as exc:
        raise InputError(f"cannot serve the camera page on {host}:{port}: {exc.strerror}; "
                         "choose another --port") from None
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="watch-page", daemon=True).start()
    return server


def _keep_info_fresh(session, view: RobotView, stop: threading.Event, timeout_s: float) -> None:
    while not stop.wait(INFO_EVERY_S):
        try:
            info, problem = ask_info(session, view.robot, timeout_s), None
        except InputError:
            info, problem = view.info, f"no answer on info since {time.strftime('%H:%M:%S')}"
        with view.lock:
            view.info, view.info_problem = info, problem


def watch(
    robot: Annotated[str, typer.Option("--robot", help="the robot to watch")],
    port: Annotated[int, typer.Option("--port", min=0, max=65535,
                                      help="the camera page's port (0: any free one)")] = 8090,
    host: Annotated[str, typer.Option("--host", help="where the camera page listens; anyone who reaches it "
                                                     "sees the camera")] = "127.0.0.1",
    timeout_s: Annotated[float, typer.Option("--timeout", min=0.1, help="seconds to wait for the robot's info")] = 5.0,
    every_s: Annotated[float, typer.Option("--every", min=0.5,
                                           help="seconds between plain lines (not a terminal)")] = 5.0,
    connect: Connect = None,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Watch one robot live: a summary in the terminal, its camera on a local web page; Ctrl-C ends it."""
    from rich.console import Console
    from rich.live import Live
    from rich.table import Table
    from rich.text import Text

    from .wire import check_robot_id, robot_keys

    keys = robot_keys(check_robot_id(robot))
    session, refusals = open_checked(connect, zenoh_config, [keys.state, keys.camera, keys.cmd])
    stop, console = stop_on_signals(), Console()
    for key in (keys.state, keys.camera):  # commands may stay hidden (an observer's do), these may not
        if key in refusals:
            warn(refusals[key])
    try:
        view = RobotView(robot, ask_info(session, robot, timeout_s), refusals.get(keys.cmd))
        server = camera_server(view, host, port)
    except BaseException:
        session.close()
        raise
    url = f"http://{host if ':' not in host else f'[{host}]'}:{server.server_address[1]}/"

    def on_sample(sample) -> None:  # zenoh's thread: never raise, whatever arrives
        payload = b""
        try:
            payload, attachment, size = sample_bytes(sample)
            decoded = decode(str(sample.key_expr), payload, attachment) if size == len(payload) else \
                Decoded("bad", size, problem="too large to read")
        except Exception as exc:  # noqa: BLE001 - one bad message must not end the watch
            decoded = Decoded("bad", -1, problem=f"unreadable sample ({type(exc).__name__})")
        view.take(decoded, payload if decoded.kind == "camera" else b"")

    watched = [keys.state, keys.camera] + ([] if keys.cmd in refusals else [keys.cmd])
    subscribers = [session.declare_subscriber(key, on_sample) for key in watched]
    refresher = threading.Thread(target=_keep_info_fresh, args=(session, view, stop, timeout_s), daemon=True)
    refresher.start()
    print(f"watching {robot}; camera: {url}", flush=True)

    def table() -> Table:
        grid = Table.grid(padding=(0, 2))
        for label, value in view.rows(url):
            grid.add_row(Text(label, style="bold"), Text(value))  # Text: a payload's "[...]" is not markup
        return grid

    try:
        if console.is_terminal:
            with Live(table(), console=console, refresh_per_second=4) as live:
                while not stop.wait(0.25):
                    live.update(table())
        else:
            while not stop.wait(every_s):
                print("; ".join(f"{label} {value}" for label, value in view.rows(url)), flush=True)
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()
        server.shutdown()
        server.server_close()
        stop.set()
        refresher.join(timeout_s + 1)
        session.close()


def register(app: typer.Typer) -> None:
    app.command("watch", help="Watch one robot live: state, commands, replies, link; its camera in a browser.")(watch)
