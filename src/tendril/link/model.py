"""What the emulated link is: its settings, profiles and limits, and the message that changes it.

``LinkSettings`` is the one list of the link's fields. Everything else that names
them is made from it: the change message ``LinkChange`` (each field optional),
a process's link settings (``option_fields``: ``TENDRIL_LINK_PROFILE``,
``TENDRIL_DELAY_MS``, ...) and the flags of ``tendril sim`` made from those. A
new impairment is one field here, and ``emulation.Link`` drawing it.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model
from pydantic.fields import FieldInfo

from tendril.errors import InputError, describe_briefly

# A reordered message waits one more delay_ms, and at least this long, so that
# reordering still shows on a link whose delay is (near) zero.
REORDER_MIN_HOLD_MS = 1.0
# The longest delay a link may have (10 minutes one way: farther than Mars at
# its closest) and its largest jitter.
MAX_DELAY_MS = 600_000.0
MAX_JITTER_MS = 60_000.0

# The profile's name among a process's settings and flags: `profile` alone
# would say nothing there (TENDRIL_LINK_PROFILE, --link-profile).
PROFILE_OPTION = "link_profile"


class LinkMessage(BaseModel):
    """A link message on the wire: as strict as every message of tendril.wire."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    def to_json(self) -> bytes:
        """Compact JSON; fields that are None appear as null."""
        return self.model_dump_json().encode()


class LinkSettings(LinkMessage):
    """The emulated link between learner and robot, applied in both directions.

    One-way delay is normal with mean ``delay_ms`` and standard deviation
    ``jitter_ms`` (cut at 0); a message is lost with probability ``loss``, sent
    twice with probability ``duplicate`` (each copy with its own delay) and,
    with probability ``reorder``, held back by one more ``delay_ms`` (at least
    REORDER_MIN_HOLD_MS) so that later messages overtake it.

    Every field but ``profile`` is an impairment: its description is the help
    of its flag, and its zero value leaves messages alone.
    """

    profile: str = Field("none", description="the named profile these values started from")
    delay_ms: float = Field(0.0, ge=0.0, le=MAX_DELAY_MS, description="mean one-way delay, ms")
    jitter_ms: float = Field(0.0, ge=0.0, le=MAX_JITTER_MS, description="standard deviation of the one-way delay, ms")
    loss: float = Field(0.0, ge=0.0, le=1.0, description="probability that a message is lost")
    duplicate: float = Field(0.0, ge=0.0, le=1.0, description="probability that a message arrives twice")
    reorder: float = Field(0.0, ge=0.0, le=1.0, description="probability that a message is held back and overtaken")

    @property
    def is_perfect(self) -> bool:
        """True when messages pass at once and unchanged (the link can call straight through)."""
        return not any(getattr(self, name) for name in impairments(type(self)))


def impairments(model: type[LinkSettings] = LinkSettings) -> tuple[str, ...]:
    """The fields of ``model`` that shape a message's fate: all but ``profile``."""
    return tuple(name for name in model.model_fields if name != "profile")


LINK_PROFILES: dict[str, LinkSettings] = {
    "none": LinkSettings(profile="none"),
    # a switched LAN: about a millisecond, no loss
    "lan": LinkSettings(profile="lan", delay_ms=1.0, jitter_ms=0.2),
    # Earth to the Deep Space Gateway in lunar orbit: ~1.3 s light time one way;
    # jitter and loss are our assumptions (docs/protocol.md), no figures are published
    "gateway": LinkSettings(
        profile="gateway", delay_ms=1300.0, jitter_ms=20.0, loss=0.01, duplicate=0.001, reorder=0.001
    ),
    # the gateway's impairments, time-scaled for tests: short delay, exaggerated faults
    "gateway-fast": LinkSettings(
        profile="gateway-fast", delay_ms=40.0, jitter_ms=20.0, loss=0.05, duplicate=0.05, reorder=0.05
    ),
}


class _Change(LinkMessage):
    """A change of the link: start from ``profile`` (or the current settings) and override fields."""

    profile: str | None = None

    def apply(self, current: LinkSettings) -> LinkSettings:
        """The new settings (of ``current``'s model); InputError names an unknown profile or a bad value."""
        if self.profile is None:
            base = current
        elif self.profile in LINK_PROFILES:
            base = LINK_PROFILES[self.profile]
        else:
            raise InputError(f"unknown link profile {self.profile!r}; known: {', '.join(LINK_PROFILES)}")
        fields = self.model_dump(exclude_none=True, exclude={"profile"})
        try:
            return type(current).model_validate(base.model_dump() | fields)
        except ValidationError as exc:
            raise InputError(f"bad link settings: {describe_briefly(exc)}") from None


@cache
def change_model(model: type[LinkSettings] = LinkSettings) -> type[_Change]:
    """The change message of ``model``: each of its fields, of its type or None (left as it is).

    Values are checked when the change is applied, against ``model``: a change
    that is out of range still reads, and its answer says what is wrong.
    """
    fields: dict[str, Any] = {
        field: (info.annotation | None, Field(None, description=info.description))
        for field, info in model.model_fields.items()
    }
    return create_model(model.__name__.removesuffix("Settings") + "Change", __base__=_Change,
                        __module__=__name__, __doc__=_Change.__doc__, **fields)


LinkChange = change_model(LinkSettings)


def link_settings(profile: str = "none", **overrides: float | None) -> LinkSettings:
    """A named profile with some fields overridden (None leaves a field as the profile has it)."""
    try:
        change = LinkChange(profile=profile, **overrides)
    except ValidationError as exc:
        raise InputError(f"bad link settings: {describe_briefly(exc)}") from None
    return change.apply(LINK_PROFILES["none"])


def option_fields(model: type[LinkSettings] = LinkSettings) -> dict[str, tuple[Any, FieldInfo]]:
    """The link as a process's options (settings, flags), as pydantic field definitions.

    PROFILE_OPTION picks the profile (``none`` unless given); each impairment
    has its own name and is None unless given, which leaves the profile's value.
    """
    profile = model.model_fields["profile"]
    fields: dict[str, tuple[Any, FieldInfo]] = {
        PROFILE_OPTION: (profile.annotation, Field(profile.default, description=f"one of {', '.join(LINK_PROFILES)}")),
    }
    for name in impairments(model):
        info = model.model_fields[name]
        fields[name] = (info.annotation | None, Field(None, description=info.description))
    return fields


class LinkStats(LinkMessage):
    """One direction of a robot's emulated link: what it holds now, what it dropped since the robot started."""

    queued: int = Field(ge=0, description="messages waiting in the link for their due time")
    queued_bytes: int = Field(ge=0, description="their payload bytes")
    lost: int = Field(ge=0, description="messages lost by the emulation (the link's loss)")
    dropped_full: int = Field(ge=0, description="messages dropped because a queue was full")
