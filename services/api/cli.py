"""`tendril api`: serve the policy registry over HTTP (uvicorn, one worker)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tendril.options import ZenohConfig
from tendril.processes import Interrupted


def register(app: typer.Typer) -> None:
    app.command(help="Serve the policy registry (REST API and web page) until SIGINT or SIGTERM.")(api)


def _check_router(settings) -> None:
    """The router the gateway hands runs through answers now: one line, not uvicorn's startup traceback."""
    from tendril.errors import InputError, Unreachable
    from tendril.zenoh_config import open_session

    connect = [settings.router_endpoint] if settings.router_endpoint else None
    try:
        open_session("client", connect=connect, connect_timeout_s=5.0, config_file=settings.zenoh_config).close()
    except InputError as exc:
        raise Unreachable(f"the gateway cannot reach its Zenoh router: {exc} (without --connect the gateway "
                          "starts, and POST /runs answers 503)") from None


def api(
    host: Annotated[str | None, typer.Option(help="address to listen on; default TENDRIL_API_HOST, 127.0.0.1")] = None,
    port: Annotated[int | None, typer.Option(help="port; default TENDRIL_API_PORT or 8000")] = None,
    connect: Annotated[str | None, typer.Option(help="Zenoh router for training runs; default TENDRIL_ROUTER_ENDPOINT")] = None,
    zenoh_config: ZenohConfig = None,
) -> None:
    import uvicorn

    from .app import create_app
    from .settings import load_api_settings
    from .storage import open_registry

    settings = load_api_settings(api_host=host, api_port=port, router_endpoint=connect,
                                 zenoh_config=zenoh_config)
    open_registry(settings.db_path()).close()  # a bad TENDRIL_DB is a clean error here, not a startup traceback
    # One worker: the registry keeps its caches in this process (docs/api.md).
    dispatcher = None
    if settings.router_endpoint or settings.zenoh_config:
        from tendril.zenoh_config import zenoh_config as check_config

        from .zenoh_dispatch import ZenohDispatcher

        check_config("client", config_file=settings.zenoh_config)  # a bad file fails here, in one line
        _check_router(settings)

        def dispatcher(registry):
            return ZenohDispatcher(registry, settings.router_endpoint, config_file=settings.zenoh_config,
                                   stale_after_s=settings.api_run_stale_s)

    try:
        uvicorn.run(create_app(settings, dispatcher), host=settings.api_host, port=settings.api_port, workers=1,
                    log_level="warning", access_log=False)
    except Interrupted:  # uvicorn shut down cleanly on the signal, then raised it again for the previous handler
        pass
