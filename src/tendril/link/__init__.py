"""The emulated link between learner and robot: what it is (``model``) and how it treats each message (``emulation``).

``LinkSettings`` lists the link's fields once; the change message, a process's
link settings and the flags of ``tendril sim`` are made from it.
"""

from .emulation import (DEFAULT_MAX_QUEUED, DEFAULT_MAX_QUEUED_BYTES, LATENCY_SWITCH_INTERVAL_S, Delivery, DropCounter,
                        Link, Scheduler, favour_latency, seeded_rng)
from .model import (LINK_PROFILES, MAX_DELAY_MS, MAX_JITTER_MS, PROFILE_OPTION, REORDER_MIN_HOLD_MS, LinkChange,
                    LinkMessage, LinkSettings, LinkStats, change_model, impairments, link_settings, option_fields)

__all__ = [
    "DEFAULT_MAX_QUEUED", "DEFAULT_MAX_QUEUED_BYTES", "LATENCY_SWITCH_INTERVAL_S", "LINK_PROFILES", "MAX_DELAY_MS",
    "MAX_JITTER_MS", "PROFILE_OPTION", "REORDER_MIN_HOLD_MS", "Delivery", "DropCounter", "Link", "LinkChange",
    "LinkMessage", "LinkSettings", "LinkStats", "Scheduler", "change_model", "favour_latency", "impairments",
    "link_settings", "option_fields", "seeded_rng",
]
