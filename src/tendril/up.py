"""`tendril up`: the whole system on one machine, as separate processes, learning one policy.

Router, robot services, gateway and learner start on embedded defaults (a
Python Zenoh router, SQLite); a planar training run goes through the gateway
to the learner; its policy comes back over REST and is printed with the
address of the web page. Every child is stopped on exit, Ctrl-C included.

The plane is secure by default: a CA and one certificate per process (made
once in DATA/pki), ``tls/`` with mutual authentication, and the router's
access control (docs/security.md). Each robot runs in its own process under
its own identity, so that one robot cannot speak for another.
``--insecure`` gives the plain ``tcp/`` plane, with a warning.
"""

from __future__ import annotations

import math
import os
import secrets
import signal
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

from .errors import InputError
from .files import write_new
from .processes import Interrupted

if TYPE_CHECKING:  # imported where they are used, so that `tendril --help` stays fast
    from .gateway_client import GatewayClient
    from .processes import ProcessGroup

STARTUP_TIMEOUT_S = 180.0
LEARNER_ID = "learner-1"


def register(app: typer.Typer) -> None:
    app.command("up")(up)


def up(
    exit_after_train: Annotated[bool, typer.Option(
        "--exit-after-train", help="exit 0 once the policy is printed")] = False,
    link_profile: Annotated[str, typer.Option(
        "--link-profile", help="link between robot and learner (none, lan, gateway, gateway-fast)")] = "none",
    iterations: Annotated[int, typer.Option("--iterations", min=1, help="iterations per execution")] = 1500,
    executions: Annotated[int, typer.Option("--executions", min=1, help="independent executions of the run")] = 4,
    robots: Annotated[int, typer.Option(
        "--robots", min=1, max=64, help="simulated robots, one per parallel execution")] = 2,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    router_port: Annotated[int, typer.Option("--router-port", min=1, max=65535)] = 7447,
    port: Annotated[int, typer.Option("--port", min=1, max=65535, help="the gateway's HTTP port")] = 8000,
    data: Annotated[Path, typer.Option(
        "--data", help="registry, checkpoints, certificates and logs live here")] = Path(".tendril"),
    insecure: Annotated[bool, typer.Option(
        "--insecure", help="plain tcp/ without certificates or access control")] = False,
    resume: Annotated[bool, typer.Option(
        "--resume", help="continue the run an earlier `tendril up` left unfinished (default: cancel it, start anew)")] = False,
) -> None:
    """Start router, robots, learner and gateway; train a planar policy through the gateway; show it."""
    try:
        _up(exit_after_train, link_profile, iterations, executions, robots, seed, router_port, port, data, insecure,
            resume)
    except RuntimeError as exc:  # a service failed to start or the run failed: say which, no traceback
        Console(stderr=True).print(f"[bold red]error:[/] {exc}", highlight=False)
        raise typer.Exit(1) from None




def expected_run_s(link, iterations: int, executions: int, robots: int) -> float:
    """A run's least duration over ``link``: every step waits one round trip, robots work side by side."""
    return iterations * math.ceil(executions / robots) * 2 * link.delay_ms / 1000

def write_token(data: Path, token: str) -> Path:
    """The gateway's write token in DATA/api-token, readable by its owner only (made 0600, never wider)."""
    data.mkdir(parents=True, exist_ok=True)
    write_new(data / "api-token", (token + "\n").encode(), 0o600)
    return data / "api-token"


def _up(exit_after_train: bool, link_profile: str, iterations: int, executions: int, robots: int, seed: int,
        router_port: int, port: int, data: Path, insecure: bool, resume: bool = False) -> None:
    from tendril.experiments.report import print_beside_paper
    from .gateway_client import GatewayClient
    from .processes import SIM_READY, ProcessGroup, port_in_use, start_api, start_learner, start_router, start_sim
    from .link import LINK_PROFILES

    if link_profile not in LINK_PROFILES:
        raise InputError(f"unknown link profile {link_profile!r}; known: {', '.join(LINK_PROFILES)}")
    for what, flag, p in (("router", "--router-port", router_port), ("gateway", "--port", port)):
        if port_in_use(p):
            raise InputError(f"port {p} for the {what} is taken (another `tendril up`?); choose another with {flag}")
    console = Console()
    expected_s = expected_run_s(LINK_PROFILES[link_profile], iterations, executions, robots)
    if expected_s > 120:
        Console(stderr=True).print(
            f"[bold yellow]note:[/] over link {link_profile!r} each step waits a round trip: this run takes about "
            f"{expected_s / 60:.0f} min ({iterations} iterations x {math.ceil(executions / robots)} execution(s) per "
            "robot); fewer --iterations or more --robots shorten it", highlight=False)
    url = f"http://127.0.0.1:{port}"
    token = os.environ.get("TENDRIL_API_TOKEN") or secrets.token_urlsafe(24)
    token_file = write_token(data, token)  # the user's first REST write needs it
    upload_token = secrets.token_urlsafe(24)  # the learner's: it may upload policies and nothing else
    robot_ids = [f"tendril-{k + 1}" for k in range(robots)]
    # each child gets only the secrets its own work needs
    base_env = {"TENDRIL_API_TOKEN": "", "TENDRIL_API_UPLOAD_TOKEN": ""}
    api_env = {**base_env, "TENDRIL_API_TOKEN": token, "TENDRIL_API_UPLOAD_TOKEN": upload_token,
               "TENDRIL_DB": str(data / "registry.db")}
    learner_env = {**base_env, "TENDRIL_API_TOKEN": upload_token, "TENDRIL_LEARNER_ID": LEARNER_ID}
    config_of: dict[str, Path] = {}  # each child's Zenoh config (--zenoh-config), by role or robot id
    if insecure:
        endpoint = f"tcp/127.0.0.1:{router_port}"
        Console(stderr=True).print(
            "[bold yellow]warning:[/] --insecure: plain tcp/ without certificates or access control; anyone who "
            f"reaches {endpoint} controls the robots and can poison the policies served", highlight=False)
    else:
        from .secure_plane import GATEWAY_ID, ROUTER_ID, secure_plane

        plane = secure_plane(data, router_port, robot_ids, LEARNER_ID)
        endpoint = plane.endpoint
        config_of = {"router": plane.config("router", ROUTER_ID), "api": plane.config("gateway", GATEWAY_ID),
                     "learner": plane.config("learner", LEARNER_ID),
                     **{r: plane.config("robot", r) for r in robot_ids}}
    started = time.monotonic()
    stop = StopSignal.install()
    with ProcessGroup(data / "logs") as group, GatewayClient(url, token, timeout_s=30) as gateway:
        with console.status("starting router, robots, gateway and learner") as status:
            start_router(group, endpoint, env=base_env, zenoh_config=config_of.get("router"))
            status.update("router up; starting the robots (the renderer's first picture takes a few seconds)")
            link = ["--link-profile", link_profile]
            if insecure:
                start_sim(group, endpoint, robot_ids, link_args=link, name="robot_sim", timeout_s=STARTUP_TIMEOUT_S,
                          env=base_env)
            else:  # one process, and so one identity, per robot
                sims = [start_sim(group, endpoint, [r], link_args=link, name=f"robot_sim-{r}", env=base_env,
                                  wait=False, zenoh_config=config_of[r]) for r in robot_ids]
                for sim in sims:
                    sim.wait_for(SIM_READY, STARTUP_TIMEOUT_S)
            start_api(group, endpoint, port, env=api_env, zenoh_config=config_of.get("api"))
            gateway.wait_healthy(60.0, while_waiting=group.check)
            # before the learner starts: it resumes the runs it holds unless the gateway has them ended
            kept = settle_unfinished(gateway, resume, Console(stderr=True))
            start_learner(group, endpoint, data / "runs", api_url=url, env=learner_env,
                          zenoh_config=config_of.get("learner"))
        console.print(f"system up in {time.monotonic() - started:.1f} s: router {endpoint}, robots "
                      f"{', '.join(robot_ids)} (link {link_profile}), gateway {url}; logs in {data / 'logs'}")
        console.print(f"write token for the REST API: in {token_file} (Authorization: Bearer ...; "
                      "TENDRIL_API_TOKEN chooses one)", highlight=False, soft_wrap=True)
        if not insecure:
            from .secure_plane import OPERATOR_ID

            console.print(f"secure plane: mTLS and access control; as an operator: --zenoh-config "
                          f"{plane.config('operator', OPERATOR_ID)}")
        if kept is None:
            kept = gateway.post_json("/runs", {"scenario": "planar", "robots": robot_ids, "iterations": iterations,
                                               "seed": seed, "executions": executions})["id"]
        policy_id = _follow_run(gateway, kept, console, stop, group)
        table = gateway.get_json(f"/policies/{policy_id}/table")
        console.print(f"learned policy {policy_id} fetched over REST ({url}/policies/{policy_id}/table), "
                      f"{time.monotonic() - started:.1f} s after start:")
        print_beside_paper(table["percent"], console)
        console.print(f"web page: [bold]{url}/ui/policies/{policy_id}[/]   policy file: {url}/policies/{policy_id}/download")
        if exit_after_train:
            return
        stop.serving = True
        console.print("serving; press Ctrl-C to stop every service")
        while not stop.wait(0.5):
            group.check()
        console.print("stopping")


UNFINISHED = ("queued", "running", "interrupted", "stale")


def settle_unfinished(gateway: GatewayClient, resume: bool, console: Console) -> str | None:
    """Runs an earlier `up` on this --data left unfinished: cancel them all, or keep the newest to resume.

    Returns the kept run's id (None: start a new run). Never two runs at once: what is not kept is
    cancelled before the learner, which would resume it, starts.
    """
    unfinished = [run for status in UNFINISHED
                  for run in gateway.get_json(f"/runs?status={status}&limit=100")["runs"]]
    unfinished.sort(key=lambda run: run["created_at"], reverse=True)
    kept = unfinished[0] if resume and unfinished else None
    for run in unfinished:
        progress = run["progress"]
        where = f"{run['status']} at {progress['iteration']}/{progress['total']}"
        if run is kept:
            console.print(f"resuming run {run['id']}, which an earlier `tendril up` left {where}", highlight=False,
                          soft_wrap=True)
            continue
        gateway.post_json(f"/runs/{run['id']}/cancel", {})
        console.print(f"run {run['id']} of an earlier `tendril up` was {where}: cancelled it, a new run starts "
                      "(--resume continues it instead)", highlight=False, soft_wrap=True)
    return None if kept is None else kept["id"]


class StopSignal:
    """SIGINT or SIGTERM: while starting, abort at once (the process group stops the children);
    once ``serving``, only set the event the main loop waits on."""

    def __init__(self) -> None:
        self.serving = False
        self.signum = signal.SIGINT
        self._event = threading.Event()

    @classmethod
    def install(cls) -> StopSignal:
        stop = cls()
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, stop._on_signal)
        return stop

    def _on_signal(self, signum: int, _frame: object) -> None:
        already = self._event.is_set()
        self._event.set()
        self.signum = signum
        if not self.serving and not already:
            raise Interrupted(signum)

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout_s: float) -> bool:
        return self._event.wait(timeout_s)


def _follow_run(gateway: GatewayClient, run_id: str, console: Console, stop: StopSignal, group: ProcessGroup) -> int:
    from tendril.console import progress_bar

    with progress_bar(console) as bar:
        task = bar.add_task(f"training run {run_id} through the gateway", total=None)
        while not stop.is_set():
            group.check()
            run = gateway.get_json(f"/runs/{run_id}")
            progress = run["progress"]
            if progress.get("total"):
                bar.update(task, completed=progress.get("iteration") or 0, total=progress["total"])
            if run["status"] == "succeeded" and run.get("policy_id") is not None:
                return int(run["policy_id"])
            if run["status"] in ("failed", "cancelled"):
                raise RuntimeError(f"run {run_id} {run['status']}: {run.get('error')}")
            time.sleep(0.2)
    raise Interrupted(stop.signum)
