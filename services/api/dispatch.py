"""How the gateway hands training runs to a learner, without knowing how they travel.

The gateway stores a run (status ``queued``) and calls ``submit``; the
dispatcher gets it to a learner (over Zenoh in production) and reports back
through the RunStore it was built with:

* ``runs.assign_learner(run_id, learner)`` once a learner has taken the run,
  when learners have ids (the Zenoh dispatcher takes reports only from it);
* ``runs.report_progress(run_id, iteration, total)`` now and then (the run
  becomes ``running``; each call is one fsynced write, so a few a second at most);
* the learner uploads its policy with ``POST /policies`` and
  ``provenance.run_id = run_id``; the upload alone links nothing;
* ``runs.finish(run_id, policy_id, None)`` on success, which links the policy
  to the run (it must name the run in ``provenance.run_id``; None: no policy),
  ``runs.finish(run_id, None, "what failed")`` on failure.

All return False, changing nothing, once the run has finished or was cancelled.

A dispatcher that places runs itself (the Zenoh one: several learners, robots leased per run) also
uses ``leases.acquire`` before it hands a run out, ``runs.set_queued_reason`` while a run waits,
``runs.assign_learner`` *before* sending (so that of two gateways only one sends), and
``runs.reassign`` / ``runs.requeue`` when the run's learner is gone. A run that waits stays queued:
``submit`` returns without raising.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from .schemas import RunRequest
from .storage import Registry


class RunDispatcher(Protocol):
    def submit(self, run: RunRequest, run_id: str) -> None:
        """Start the run; return at once. ``run.warm_start`` is a policy id or None.

        Raising refuses the run: it is marked failed with the exception's message.
        """

    def cancel(self, run_id: str) -> None:
        """Stop the run if it is still going (best effort; the run is already marked cancelled)."""

    def close(self) -> None:
        """The gateway shuts down: stop what was started, release connections."""


# create_app builds the registry first, then the dispatcher from it, so that the
# dispatcher can report into the same database the API reads.
DispatcherFactory = Callable[[Registry], RunDispatcher]
