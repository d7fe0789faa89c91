"""The API gateway: a FastAPI app over the policy registry, built by create_app."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio
from fastapi import FastAPI

from tendril import __version__

from .dispatch import DispatcherFactory
from .errors import install_error_handlers
from .limits import RequestGate
from .routers import aliases, health, policies, runs, web
from .settings import ApiSettings, load_api_settings
from .storage import open_registry
from .storage.urls import shown

log = logging.getLogger("tendril.api")


def create_app(settings: ApiSettings | None = None, dispatcher: DispatcherFactory | None = None) -> FastAPI:
    """The app over the registry at settings.registry_url(); ``dispatcher`` builds the RunDispatcher
    from the registry (without one, POST /runs answers 503).

    The database is opened when the app starts (ASGI lifespan) and closed when it
    stops, so one app can be started and stopped more than once.
    """
    settings = settings or load_api_settings()
    if not settings.writes_open:
        log.warning("no TENDRIL_API_TOKEN: the registry is read-only until one is set")

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        url = settings.registry_url()
        registry = open_registry(url)  # migrates it to this gateway's schema first (storage/migrate.py)
        log.info("registry: %s", shown(url))  # never the password
        learner = dispatcher(registry) if dispatcher is not None else None
        app.state.registry, app.state.dispatcher = registry, learner
        app.state.upload_limiter = anyio.CapacityLimiter(1)  # POST /policies parses in one thread: see there
        try:
            yield
        finally:
            if learner is not None:
                learner.close()
            registry.close()

    # docs_url, redoc_url and openapi_url off: routers/web.py serves them behind the read token
    app = FastAPI(title="Tendril policy registry", version=__version__, lifespan=lifespan,
                  docs_url=None, redoc_url=None, openapi_url=None,
                  description="Stores the search policies learned by Tendril's learners and serves them for reuse. "
                              "See docs/api.md.")
    app.state.settings = settings
    install_error_handlers(app)
    for module in (health, policies, aliases, runs, web):
        app.include_router(module.router)
    app.add_middleware(RequestGate, settings=settings, uploads=frozenset({("POST", policies.UPLOAD_PATH)}))
    return app
