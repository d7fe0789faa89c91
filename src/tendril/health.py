"""`tendril health sim|learner|api`: exit 0 when the service of this host answers, 1 with the reason.

For container healthchecks: each check asks the service itself, through the
same router or port it serves on, not merely whether its process exists.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from .options import Connect, ZenohConfig

health_app = typer.Typer(no_args_is_help=True, help="Check that a service answers (for healthchecks).")


def register(app: typer.Typer) -> None:
    app.add_typer(health_app, name="health")


def _verdict(problems: list[str]) -> None:
    if problems:
        print("unhealthy: " + "; ".join(problems), file=sys.stderr)
        raise typer.Exit(1)
    print("healthy")


def _settings_and_session(connect: str | None, zenoh_config: Path | None, timeout_s: float):
    """This host's settings, and a client session to the router they (or --connect) name."""
    from .settings import load_settings
    from .zenoh_config import open_session

    settings = load_settings(router_endpoint=connect, zenoh_config=zenoh_config)
    return settings, open_session("client", connect=settings.connect_endpoints, connect_timeout_s=timeout_s,
                                  config_file=settings.zenoh_config)


@health_app.command("sim")
def sim(timeout_s: Annotated[float, typer.Option("--timeout", min=0.1)] = 5.0,
        connect: Connect = None, zenoh_config: ZenohConfig = None) -> None:
    """Every robot of this host (TENDRIL_ROBOTS, @hostname resolved) answers on its info key."""
    from .robot_client import NoReply, RobotClient

    settings, session = _settings_and_session(connect, zenoh_config, timeout_s)
    problems = []
    try:
        for robot in settings.robots:
            client = RobotClient(session, robot)
            try:
                if client.info(timeout_s=timeout_s).robot != robot:
                    problems.append(f"{robot} answered with another id")
            except NoReply:
                problems.append(f"robot {robot} does not answer")
            finally:
                client.close()
    finally:
        session.close()
    _verdict(problems)


@health_app.command("learner")
def learner(timeout_s: Annotated[float, typer.Option("--timeout", min=0.1)] = 5.0,
            connect: Connect = None, zenoh_config: ZenohConfig = None) -> None:
    """This host's learner (TENDRIL_LEARNER_ID, @hostname resolved) answers on its alive key."""
    from .wire import learner_alive_key

    settings, session = _settings_and_session(connect, zenoh_config, timeout_s)
    try:
        answered = any(r.ok is not None for r in session.get(learner_alive_key(settings.learner_id),
                                                             timeout=timeout_s))
    finally:
        session.close()
    _verdict([] if answered else [f"learner {settings.learner_id} does not answer"])


@health_app.command("api")
def api(timeout_s: Annotated[float, typer.Option("--timeout", min=0.1)] = 5.0,
        port: Annotated[int | None, typer.Option("--port", min=1, max=65535,
                                                 help="the gateway's port (TENDRIL_API_PORT, default 8000)")] = None,
        host: Annotated[str, typer.Option("--host", help="where the gateway is")] = "127.0.0.1") -> None:
    """The gateway (on this host unless --host) answers GET /health with status ok."""
    from tendril.api.settings import load_api_settings

    from .gateway_client import GatewayClient, GatewayError

    port = port or load_api_settings().api_port
    with GatewayClient(f"http://{host}:{port}", timeout_s=timeout_s, attempts=1) as gateway:
        try:
            ok = gateway.health().get("status") == "ok"
        except GatewayError as exc:
            _verdict([f"no gateway on port {port}: {exc.reason}"])
            return
    _verdict([] if ok else ["the gateway's /health is not ok"])
