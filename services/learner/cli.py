"""`tendril train` (one run against running robots) and `tendril learner` (the job service)."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Annotated

import typer

from tendril.errors import InputError, OutputError, Unreachable
from tendril.options import Connect, ZenohConfig


def configure_logging(verbose: bool = False) -> None:
    """Routine events (a run finished, resumed, cancelled) at INFO, shown; what needs a look at WARNING;
    --verbose adds DEBUG, and the HTTP client's line per request."""
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if not verbose:
        for chatty in ("httpx", "httpcore"):
            logging.getLogger(chatty).setLevel(logging.WARNING)


def train(
    out: Annotated[Path, typer.Option("--out", help="write the policy file here (JSON)")],
    robot: Annotated[list[str] | None, typer.Option(
        "--robot", help="robot id; repeat for several (default: every robot found)")] = None,
    scenario: Annotated[str, typer.Option("--scenario", help="scenario name or file (the robot's)")] = "planar",
    iterations: Annotated[int | None, typer.Option(
        "--iterations", min=1, help="iterations per execution (scenario's by default)")] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    run: Annotated[str | None, typer.Option("--run", help="run id; the same id resumes an interrupted run")] = None,
    executions: Annotated[int, typer.Option(
        "--executions", min=1, help="independent executions, spread over the robots")] = 1,
    start_state: Annotated[list[int] | None, typer.Option(
        "--start-state", help="0-based start state per execution")] = None,
    connect: Connect = None,
    runs_dir: Annotated[Path, typer.Option("--runs-dir", help="checkpoints live here")] = Path(".tendril/runs"),
    warm_start: Annotated[Path | None, typer.Option("--warm-start", help="start theta from this policy file")] = None,
    checkpoint_s: Annotated[float, typer.Option("--checkpoint-s", min=0.01, help="seconds between checkpoints")] = 1.0,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Train a search policy against running robot services (`tendril sim`)."""
    from rich.console import Console

    from tendril.console import progress_bar
    from tendril.files import check_writable_file, load_scenario, write_json
    from tendril.policy_file import PolicyFile
    from tendril.settings import load_settings
    from tendril.zenoh_config import open_session

    from .train import new_run_id
    from .train import train as run_training

    from tendril.link import favour_latency

    configure_logging(verbose)
    favour_latency()
    check_writable_file(out)
    settings = load_settings(router_endpoint=connect, zenoh_config=zenoh_config)
    sc = load_scenario(scenario)
    theta0, warm_from = None, None
    if warm_start is not None:
        try:
            warm = PolicyFile.model_validate_json(warm_start.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"--warm-start {warm_start}: not a readable policy file ({exc})") from None
        theta0, warm_from = warm.theta, warm.provenance.run_id
    steps = iterations or sc.learning.iterations
    console = Console(stderr=True)
    run = run or new_run_id()
    console.print(f"run {run}", highlight=False)  # the id to resume with, should this command be stopped
    session = open_session("client", connect=settings.connect_endpoints, connect_timeout_s=settings.connect_timeout_s,
                           config_file=settings.zenoh_config)
    try:
        with progress_bar(console) as bar:
            task = bar.add_task(f"training {executions} execution(s)", total=steps * executions)
            policy = run_training(session, sc, list(robot or []), iterations=steps, seed=seed, executions=executions,
                                  run_id=run, starts=list(start_state or []) or None, runs_dir=runs_dir, theta0=theta0,
                                  warm_start_from=warm_from, checkpoint_s=checkpoint_s,
                                  progress=lambda done, total: bar.update(task, completed=done))
    finally:
        session.close()
    try:
        write_json(out, json.loads(policy.model_dump_json()))
    except OSError as exc:
        raise OutputError(f"trained, but cannot write {out} ({exc.strerror or exc}); the run is kept: "
                          f"`tendril train --run {run} --out OTHER_FILE ...` with the same settings writes it "
                          "without training again") from None
    console.print(f"theta = {[round(t, 4) for t in policy.theta]}; wrote {out}")


def learner(
    connect: Connect = None,
    runs_dir: Annotated[Path | None, typer.Option(
        "--runs-dir", help="checkpoints and results (TENDRIL_RUNS_DIR)")] = None,
    api_url: Annotated[str | None, typer.Option(
        "--api-url", help="gateway to upload policies to (TENDRIL_API_URL)")] = None,
    checkpoint_push_s: Annotated[float, typer.Option(
        "--checkpoint-push-s", min=0.05, max=3600, envvar="TENDRIL_CHECKPOINT_PUSH_S",
        help="seconds between checkpoints left with the gateway, for another learner to take a run over")] = 5.0,
    verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Serve training jobs sent over Zenoh (by the gateway) until SIGINT or SIGTERM."""
    from tendril.link import favour_latency
    from tendril.processes import wait_for_stop_signal
    from tendril.settings import load_settings
    from tendril.security.identity import check_serves
    from tendril.wire import LEARNER_JOBS_KEY, learner_jobs_key
    from tendril.zenoh_config import config_document, document_endpoints, open_document

    from .service import LearnerService, PolicyUploader

    configure_logging(verbose)
    favour_latency()
    settings = load_settings(router_endpoint=connect, runs_dir=None if runs_dir is None else str(runs_dir),
                             api_url=api_url, zenoh_config=zenoh_config)
    document = config_document("client", connect=settings.connect_endpoints,
                               connect_timeout_s=settings.connect_timeout_s, config_file=settings.zenoh_config)
    check_serves(document, "learner", [settings.learner_id])
    session = open_document(document, settings.zenoh_config)
    service = LearnerService(session, Path(settings.runs_dir), PolicyUploader(settings.api_url, settings.api_token),
                             settings.learner_id, checkpoint_push_s)
    target = f", uploading to {settings.api_url}" if settings.api_url else ""
    where = ", ".join(document_endpoints(document))
    print(f"tendril learner ready: {settings.learner_id}, jobs on {learner_jobs_key(settings.learner_id)} and "
          f"{LEARNER_JOBS_KEY} via {where}"
          f"{target}", flush=True)
    try:
        wait_for_stop_signal()
    finally:
        service.close()
        session.close()


def deploy(
    policy: Annotated[str, typer.Option("--policy", help="policy id, or alias (latest, production, ...)")],
    robot: Annotated[str, typer.Option("--robot")] = "tendril-1",
    scenario: Annotated[str | None, typer.Option(
        "--scenario", help="for an alias: the scenario (default: the robot's)")] = None,
    api_url: Annotated[str | None, typer.Option(
        "--api-url", help="the gateway (TENDRIL_API_URL, default http://127.0.0.1:8000)")] = None,
    connect: Connect = None,
    start_state: Annotated[int | None, typer.Option(
        "--start-state", help="0-based; default: where the robot is")] = None,
    max_steps: Annotated[int, typer.Option("--max-steps", min=1)] = 200,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Fetch a stored policy and run it on a robot until a state that sees the goal."""
    from tendril.robot_client import NoReply, RobotClient
    from tendril.settings import load_settings
    from tendril.zenoh_config import open_session

    from .deploy import deploy_on_robot, fetch_policy

    settings = load_settings(router_endpoint=connect, api_url=api_url, zenoh_config=zenoh_config)
    session = open_session("client", connect=settings.connect_endpoints, connect_timeout_s=settings.connect_timeout_s,
                           config_file=settings.zenoh_config)
    try:
        probe = RobotClient(session, robot)  # the robot first: it names the scenario, and may not be there
        try:
            scenario = scenario or probe.info().scenario.name
        finally:
            probe.close()
        stored = fetch_policy(settings.api_url or "http://127.0.0.1:8000", policy, scenario or "",
                              settings.api_token)
        episode = deploy_on_robot(session, robot, stored, seed, max_steps, start_state)
    except NoReply as exc:
        raise Unreachable(f"robot {robot!r} does not answer ({exc}); is `tendril sim --robot {robot}` running "
                          "and connected to the same router?") from None
    finally:
        session.close()
    names = stored.scenario.lattice().state_names
    path = " -> ".join(names[s] for s in episode.path)
    verdict = "goal in view" if episode.reached else f"goal not in view after {max_steps} steps"
    print(f"{verdict}: {episode.steps} steps ({path})")
    if not episode.reached:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("train")(train)
    app.command("deploy")(deploy)
    app.command("learner")(learner)
