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

import os
import secrets
import signal
import socket
import time
from pathlib import Path

import typer
from rich.console import Console

from .errors import InputError

STARTUP_TIMEOUT_S = 180.0
LEARNER_ID = "learner-1"


def register(app: typer.Typer, experiment_app: typer.Typer) -> None:
    app.command("up")(up)


def up(
    exit_after_train: bool = typer.Option(False, "--exit-after-train", help="exit 0 once the policy is printed"),
    link_profile: str = typer.Option("none", "--link-profile", help="link between robot and learner (none, lan, gateway, gateway-fast)"),
    iterations: int = typer.Option(1500, "--iterations", min=1, help="iterations per execution"),
    executions: int = typer.Option(4, "--executions", min=1, help="independent executions of the run"),
    robots: int = typer.Option(2, "--robots", min=1, max=64, help="simulated robots, one per parallel execution"),
    seed: int = typer.Option(0, "--seed"),
    router_port: int = typer.Option(7447, "--router-port", min=1, max=65535),
    port: int = typer.Option(8000, "--port", min=1, max=65535, help="the gateway's HTTP port"),
    data: Path = typer.Option(Path(".tendril"), "--data", help="registry, checkpoints, certificates and logs live here"),
    insecure: bool = typer.Option(False, "--insecure", help="plain tcp/ without certificates or access control"),
) -> None:
    """Start router, robots, learner and gateway; train a planar policy through the gateway; show it."""
    try:
        _up(exit_after_train, link_profile, iterations, executions, robots, seed, router_port, port, data, insecure)
    except RuntimeError as exc:  # a service failed to start or the run failed: say which, no traceback
        Console(stderr=True).print(f"[bold red]error:[/] {exc}", highlight=False)
        raise typer.Exit(1) from None


def _up(exit_after_train: bool, link_profile: str, iterations: int, executions: int, robots: int, seed: int,
        router_port: int, port: int, data: Path, insecure: bool) -> None:
    import httpx

    from tendril.experiments.report import print_beside_paper
    from .processes import SIM_READY, ProcessGroup, start_router, start_sim, tendril_command
    from .wire import LINK_PROFILES

    if link_profile not in LINK_PROFILES:
        raise InputError(f"unknown link profile {link_profile!r}; known: {', '.join(LINK_PROFILES)}")
    for what, flag, p in (("router", "--router-port", router_port), ("gateway", "--port", port)):
        if port_in_use(p):
            raise InputError(f"port {p} for the {what} is taken (another `tendril up`?); choose another with {flag}")
    console = Console()
    url = f"http://127.0.0.1:{port}"
    token = os.environ.get("TENDRIL_API_TOKEN") or secrets.token_urlsafe(24)
    upload_token = secrets.token_urlsafe(24)  # the learner's: it may upload policies and nothing else
    robot_ids = [f"tendril-{k + 1}" for k in range(robots)]
    # each child gets only the secrets its own work needs
    base_env = {"TENDRIL_API_TOKEN": "", "TENDRIL_API_UPLOAD_TOKEN": ""}
    api_env = {"TENDRIL_API_TOKEN": token, "TENDRIL_API_UPLOAD_TOKEN": upload_token,
               "TENDRIL_DB": str(data / "registry.db")}
    learner_env = {"TENDRIL_API_TOKEN": upload_token, "TENDRIL_LEARNER_ID": LEARNER_ID}
    if insecure:
        endpoint = f"tcp/127.0.0.1:{router_port}"
        Console(stderr=True).print(
            "[bold yellow]warning:[/] --insecure: plain tcp/ without certificates or access control; anyone who "
            f"reaches {endpoint} controls the robots and can poison the policies served", highlight=False)
        env_of = {"router": base_env, "robot_sim": base_env, "api": {**base_env, **api_env},
                  "learner": {**base_env, **learner_env}}
    else:
        from .secure_plane import GATEWAY_ID, ROUTER_ID, secure_plane

        plane = secure_plane(data, router_port, robot_ids, LEARNER_ID)
        endpoint = plane.endpoint

        def env_for(role: str, name: str) -> dict[str, str]:
            return {**base_env, "TENDRIL_ZENOH_CONFIG": str(plane.config(role, name))}

        env_of = {"router": env_for("router", ROUTER_ID), "api": {**env_for("gateway", GATEWAY_ID), **api_env},
                  "learner": {**env_for("learner", LEARNER_ID), **learner_env},
                  **{r: env_for("robot", r) for r in robot_ids}}
    started = time.monotonic()
    stop = _stop_on_signals()
    with ProcessGroup(data / "logs") as group:
        with console.status("starting router, robots, gateway and learner") as status:
            start_router(group, endpoint, env=env_of["router"])
            status.update("router up; starting the robots (the renderer's first picture takes a few seconds)")
            link = ["--link-profile", link_profile]
            if insecure:
                start_sim(group, endpoint, robot_ids, link_args=link, name="robot_sim", timeout_s=STARTUP_TIMEOUT_S,
                          env=env_of["robot_sim"])
            else:  # one process, and so one identity, per robot
                sims = [start_sim(group, endpoint, [r], link_args=link, name=f"robot_sim-{r}", env=env_of[r],
                                  wait=False) for r in robot_ids]
                for sim in sims:
                    sim.wait_for(SIM_READY, STARTUP_TIMEOUT_S)
            group.start("api", tendril_command("api", "--port", str(port), "--connect", endpoint), env=env_of["api"])
            group.start("learner", tendril_command("learner", "--connect", endpoint, "--runs-dir", str(data / "runs"),
                                                   "--api-url", url), ready="tendril learner ready",
                        env=env_of["learner"])
            client = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"}, timeout=30)
            _wait_healthy(client, group)
        console.print(f"system up in {time.monotonic() - started:.1f} s: router {endpoint}, robots "
                      f"{', '.join(robot_ids)} (link {link_profile}), gateway {url}; logs in {data / 'logs'}")
        if not insecure:
            from .secure_plane import OPERATOR_ID

            console.print(f"secure plane: mTLS and access control; as an operator: --zenoh-config "
                          f"{plane.config('operator', OPERATOR_ID)}")
        run = _post(client, "/runs", {"scenario": "planar", "robots": robot_ids, "iterations": iterations,
                                      "seed": seed, "executions": executions})
        policy_id = _follow_run(client, run["id"], console, stop, group)
        table = _get(client, f"/policies/{policy_id}/table")
        console.print(f"learned policy {policy_id} fetched over REST ({url}/policies/{policy_id}/table), "
                      f"{time.monotonic() - started:.1f} s after start:")
        print_beside_paper(table["percent"], console)
        console.print(f"web page: [bold]{url}/ui/policies/{policy_id}[/]   policy file: {url}/policies/{policy_id}/download")
        if exit_after_train:
            return
        stop.serving = True
        console.print("serving; press Ctrl-C to stop every service")
        while not stop.wait(0.5):
            _check_children(group)
        console.print("stopping")


def port_in_use(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _stop_on_signals():
    """SIGINT or SIGTERM: while starting, abort at once (the process group stops the children);
    once serving, set the event the main loop waits on."""
    import threading

    stop = threading.Event()

    def handler(*_):
        already = stop.is_set()
        stop.set()
        if not getattr(stop, "serving", False) and not already:
            raise KeyboardInterrupt

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, handler)
    return stop


def _wait_healthy(client, group, timeout_s: float = 60.0) -> None:
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _check_children(group)
        try:
            if client.get("/health").status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"the gateway did not answer /health within {timeout_s} s")


def _check_children(group) -> None:
    for child in group.children:
        if child.proc.poll() is not None:
            raise RuntimeError(f"{child.name} exited with code {child.proc.returncode}:\n" + "\n".join(child.lines))


def _post(client, path: str, body: dict) -> dict:
    import httpx

    try:
        response = client.post(path, json=body)
    except httpx.HTTPError as exc:
        raise RuntimeError(f"POST {path}: the gateway does not answer ({exc})") from None
    if response.status_code >= 300:
        raise RuntimeError(f"POST {path} failed: {response.status_code} {response.text[:300]}")
    return response.json()


def _get(client, path: str) -> dict:
    import httpx

    try:
        response = client.get(path)
    except httpx.HTTPError as exc:
        raise RuntimeError(f"GET {path}: the gateway does not answer ({exc})") from None
    if response.status_code >= 300:
        raise RuntimeError(f"GET {path} failed: {response.status_code} {response.text[:300]}")
    return response.json()


def _follow_run(client, run_id: str, console: Console, stop, group) -> int:
    from tendril.console import progress_bar

    with progress_bar(console) as bar:
        task = bar.add_task(f"training run {run_id} through the gateway", total=None)
        while not stop.is_set():
            _check_children(group)
            run = _get(client, f"/runs/{run_id}")
            progress = run["progress"]
            if progress.get("total"):
                bar.update(task, completed=progress.get("iteration") or 0, total=progress["total"])
            if run["status"] == "succeeded" and run.get("policy_id") is not None:
                return int(run["policy_id"])
            if run["status"] in ("failed", "cancelled"):
                raise RuntimeError(f"run {run_id} {run['status']}: {run.get('error')}")
            time.sleep(0.2)
    raise typer.Exit(130)
