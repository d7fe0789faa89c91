"""Commands `tendril router`, `tendril sim` and `tendril snapshot`.

zenoh and sapien are imported inside the commands so that `tendril --help`
stays fast.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console

from tendril.files import check_writable_dir, load_scenario
from tendril.link import LinkSettings, option_fields
from tendril.options import ZenohConfig
from tendril.processes import wait_for_stop_signal
from tendril.settings import load_settings

LINK_HELP = (
    "Link flags override the fields of --link-profile; TENDRIL_LINK_PROFILE, TENDRIL_DELAY_MS, ... set them too."
)


def register(app: typer.Typer) -> None:
    app.command(help="Run a Zenoh router until SIGINT or SIGTERM.")(router)
    app.command(help=f"Serve simulated robots over Zenoh until SIGINT or SIGTERM. {LINK_HELP}")(sim)
    app.command(help="Render a scenario's states: DIR/features.json and DIR/mosaic.png.")(snapshot)


def link_flags(model: type[LinkSettings] = LinkSettings) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Gives a command a flag per link option of ``model``: --link-profile and one per impairment.

    The flags are made from the options' names, types and descriptions
    (``tendril.link.option_fields``) and take the place of the command's
    ``link_options`` parameter, which receives them as a dict (None: not given).
    """
    options = option_fields(model)
    flags = [
        inspect.Parameter(name, inspect.Parameter.POSITIONAL_OR_KEYWORD, default=None, annotation=Annotated[
            annotation | None,
            typer.Option(help=info.description if info.default is None else f"{info.description}; default {info.default}"),
        ])
        for name, (annotation, info) in options.items()
    ]

    def decorate(command: Callable[..., Any]) -> Callable[..., Any]:
        params = list(inspect.signature(command, eval_str=True).parameters.values())
        at = [p.name for p in params].index("link_options")

        @functools.wraps(command)
        def with_flags(**given: Any) -> Any:
            return command(link_options={name: given.pop(name) for name in options}, **given)

        params[at:at + 1] = flags
        with_flags.__signature__ = inspect.Signature(params, return_annotation=None)  # type: ignore[attr-defined]
        with_flags.__annotations__ = {p.name: p.annotation for p in params}
        return with_flags

    return decorate


def router(
    listen: Annotated[
        list[str] | None,
        typer.Option("--listen", help="endpoint to listen on (repeatable); default tcp/127.0.0.1:7447"),
    ] = None,
    zenoh_config: ZenohConfig = None,
) -> None:
    from tendril.errors import InputError
    from tendril.zenoh_config import config_document, document_endpoints, is_secured, open_document

    settings = load_settings(zenoh_config=zenoh_config)
    document = config_document("router", listen=listen or settings.connect_endpoints, config_file=settings.zenoh_config)
    used = document_endpoints(document)
    if not is_secured(document):
        Console(stderr=True).print(
            "[bold yellow]warning:[/] this router does not ask its clients for certificates (tls/ with mTLS): "
            "anyone who reaches it controls the robots and the runs (docs/security.md; `tendril certs`)",
            highlight=False, soft_wrap=True)
    try:
        session = open_document(document, settings.zenoh_config)
    except InputError as exc:
        fail(str(exc))
    print(f"tendril router ready: listening on {', '.join(used)}", flush=True)
    wait_for_stop_signal()
    session.close()


@link_flags()
def sim(
    robot: Annotated[
        list[str] | None, typer.Option("--robot", help="robot id to serve (repeatable; @hostname for this host's name); default tendril-1")
    ] = None,
    scenario: Annotated[str | None, typer.Option(help="built-in scenario name or JSON file; default planar")] = None,
    connect: Annotated[str | None, typer.Option(help="router endpoint; default tcp/127.0.0.1:7447")] = None,
    link_options: dict[str, Any] | None = None,  # --link-profile, --delay-ms, ...: link_flags makes them
    seed: Annotated[int | None, typer.Option(help="seed of the link's random draws")] = None,
    zenoh_config: ZenohConfig = None,
) -> None:
    settings = load_settings(
        zenoh_config=zenoh_config,
        robots=robot or None,
        scenario=scenario,
        router_endpoint=connect,
        **(link_options or {}),
        seed=seed,
    )
    model = load_scenario(settings.scenario)
    link = settings.link()

    from tendril.link import favour_latency
    from tendril.security.identity import check_serves
    from tendril.zenoh_config import config_document, document_endpoints, open_document

    from .scene import RenderingUnavailable
    from .service import SimHost

    favour_latency()
    document = config_document("client", connect=settings.connect_endpoints,
                               connect_timeout_s=settings.connect_timeout_s, config_file=settings.zenoh_config)
    check_serves(document, "robot", settings.robots)
    session = open_document(document, settings.zenoh_config)
    try:
        host = SimHost(session, model, settings.robots, link, settings.seed)
    except RenderingUnavailable as exc:
        session.close()
        fail(f"cannot render: {exc}")
    lattice = model.lattice()
    where = ", ".join(document_endpoints(document))
    for robot_id in host.robots:
        print(
            f"tendril sim ready: robot {robot_id} on {where} "
            f"(scenario {model.name}, {lattice.n_states} states, {lattice.n_actions} actions, link {link.profile})",
            flush=True,
        )
    wait_for_stop_signal()
    host.close()
    session.close()


def snapshot(
    scenario: Annotated[str, typer.Option(help="built-in scenario name or JSON file")],
    out: Annotated[Path, typer.Option(help="directory for features.json and mosaic.png")],
) -> None:
    model = load_scenario(scenario)
    check_writable_dir(out)

    from .scene import RenderingUnavailable
    from .snapshot import write_snapshot

    try:
        table = write_snapshot(model, out)
    except RenderingUnavailable as exc:
        fail(f"cannot render: {exc}")
    seeing = sum(s > 0 for s in table["S_obj"])
    print(
        f"snapshot of {model.name}: {len(table['states'])} states, {seeing} see the goal,"
        f" {len(table['blocked'])} moves blocked -> {out / 'features.json'}, {out / 'mosaic.png'}"
    )


def fail(message: str) -> NoReturn:
    """End the command with a message and exit code 1 (the environment, not the input, is at fault)."""
    Console(stderr=True).print(f"[bold red]error:[/] {message}", highlight=False)
    raise typer.Exit(1)
