"""What the routers take from the app: the registry, the dispatcher, the settings."""

from __future__ import annotations

from fastapi import HTTPException, Request
from starlette.concurrency import run_in_threadpool

from .dispatch import RunDispatcher
from .settings import ApiSettings
from .storage import Labels, PolicyStore, Registry, StoredPolicy


async def registry(request: Request) -> Registry:
    return request.app.state.registry


async def settings(request: Request) -> ApiSettings:
    return request.app.state.settings


async def optional_dispatcher(request: Request) -> RunDispatcher | None:
    return request.app.state.dispatcher


async def dispatcher(request: Request) -> RunDispatcher:
    found = request.app.state.dispatcher
    if found is None:
        raise HTTPException(503, "this gateway has no learner attached (no RunDispatcher), so it cannot start runs")
    return found


# Async handlers take policies from memory when they can and go to SQLite in a
# worker thread only on a miss, so the event loop never waits for the disk.
async def stored_policy(store: PolicyStore, policy_id: int) -> StoredPolicy:
    return store.peek(policy_id) or await run_in_threadpool(store.get, policy_id)


async def policy_labels(store: PolicyStore, policy_id: int) -> Labels:
    return store.peek_labels(policy_id) or await run_in_threadpool(store.labels, policy_id)
