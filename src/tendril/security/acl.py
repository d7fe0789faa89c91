"""Zenoh access control for the router: what each certificate's role may do on which key.

Python API:

- ``access_control(identities) -> dict``: ``{"access_control": {...}}`` with
  ``enabled: true``, ``default_permission: "deny"`` and the rules, subjects and
  policies of the identities given (``certs.Identity`` objects or ``ROLE:NAME``
  strings), ready to merge into the router's Zenoh configuration.
- ``role_rules(role, name) -> list[Rule]``: the rules of one identity, as
  (messages, flow, key expressions); ``access_control`` is built from them.

Zenoh checks every message twice, with the router as the point of view:
``ingress`` is a message from a client into the router, ``egress`` from the
router out to a client. A message is allowed only if a rule of its sender
allows it in and a rule of each receiver allows it out, and a rule allows a key
expression only if one of its own key expressions *includes* it (Zenoh's
``nodes_including``). Hence, per operation:

- publishing: ``put`` ingress for the publisher, and ``declare_subscriber``
  egress on ``tendril/**``: a *declared* publisher (``declare_publisher``, as
  the robot, RobotClient and the learner use) sends only while it knows of a
  matching subscriber, and the router tells it of each with the subscriber's
  own key expression (``tendril/*/camera``, an operator's ``tendril/**``), so
  the rule must include them all; ``session.put`` needs no such rule. This
  tells a publisher which subscriptions match its own keys, nothing more;
- subscribing: ``declare_subscriber`` ingress and ``put`` egress for the
  subscriber; a subscriber declared on a wider expression than its rule (say
  ``tendril/**``) is refused as a whole, so the rules name exactly what the
  project's clients declare;
- querying: ``query`` ingress and ``reply`` egress for the querier (a declared
  querier, unlike a publisher, sends without knowing of a queryable);
- serving queries: ``declare_queryable`` and ``reply`` ingress, ``query``
  egress for the queryable, where the query arrives with the *querier's* key
  expression: a robot's info queryable must accept ``tendril/*/info`` (the
  discovery query) as well as its own ``tendril/<robot>/info``;
- liveliness: ``liveliness_token`` ingress to declare one;
  ``declare_liveliness_subscriber``/``liveliness_query`` ingress and
  ``liveliness_token`` egress to watch them.

The ``router`` role gets no rules: it is the router, which checks the others.
Robots and learners get rules of their own (their keys carry their id);
gateways, operators and observers share one rule set per role.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple

from tendril.errors import InputError
from tendril.wire import KEY_ROOT
from .certs import ROLES, Identity, parse_common_name

INGRESS, EGRESS = "ingress", "egress"
LIVELINESS_WATCH = ("declare_liveliness_subscriber", "liveliness_query")
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
PER_IDENTITY_ROLES = ("robot", "learner")  # their keys carry their own id


class Rule(NamedTuple):
    """One allow rule: these messages, in this direction, on these key expressions."""

    suffix: str  # names the rule within its identity's or role's set
    messages: tuple[str, ...]
    flow: str
    key_exprs: tuple[str, ...]


def _publisher() -> Rule:
    # without it a declared publisher never learns of its subscribers and drops every put
    return Rule("publish-matching", ("declare_subscriber",), EGRESS, (f"{KEY_ROOT}/**",))


def _robot(name: str) -> list[Rule]:
    own = f"{KEY_ROOT}/{name}"
    return [
        Rule("publish", ("put",), INGRESS, (f"{own}/camera", f"{own}/state")),
        _publisher(),
        Rule("subscribe", ("declare_subscriber",), INGRESS, (f"{own}/cmd", f"{own}/link")),
        Rule("receive", ("put",), EGRESS, (f"{own}/cmd", f"{own}/link")),
        Rule("serve", ("declare_queryable", "reply"), INGRESS, (f"{own}/info", f"{own}/link")),
        # queries arrive with the querier's expression: discovery asks tendril/*/info
        Rule("queried", ("query",), EGRESS, (f"{own}/info", f"{own}/link", f"{KEY_ROOT}/*/info")),
        # `tendril health sim` runs with the robot's certificate and asks its own info
        Rule("self-check", ("query",), INGRESS, (f"{own}/info",)),
        Rule("self-check-reply", ("reply",), EGRESS, (f"{own}/info",)),
    ]


def _learner(name: str) -> list[Rule]:
    alive = f"{KEY_ROOT}/learner/{name}/alive"
    jobs = f"{KEY_ROOT}/learner/jobs"
    own_jobs = f"{KEY_ROOT}/learner/{name}/jobs"  # the runs the gateway assigns to this learner alone
    runs = f"{KEY_ROOT}/learner/runs"
    robots = f"{KEY_ROOT}/*"
    return [
        Rule("command", ("put",), INGRESS, (f"{robots}/cmd",)),
        _publisher(),
        Rule("subscribe", ("declare_subscriber",), INGRESS,
             (f"{robots}/camera", f"{robots}/state", f"{runs}/*/cancel")),
        Rule("receive", ("put",), EGRESS, (f"{robots}/camera", f"{robots}/state", f"{runs}/*/cancel")),
        # robot discovery and info; its own alive key for `tendril health learner`
        Rule("query", ("query",), INGRESS, (f"{robots}/info", alive)),
        Rule("query-reply", ("reply",), EGRESS, (f"{robots}/info", alive)),
        Rule("serve", ("declare_queryable", "reply"), INGRESS, (jobs, own_jobs, alive)),
        Rule("queried", ("query",), EGRESS, (jobs, own_jobs, alive, f"{KEY_ROOT}/learner/*/alive")),
        # its own status key, which the gateway believes, and the shared one for watchers
        Rule("report", ("put",), INGRESS, (f"{KEY_ROOT}/learner/{name}/runs/*/status", f"{runs}/*/status")),
        Rule("liveliness", ("liveliness_token",), INGRESS, (f"{KEY_ROOT}/learner/{name}",)),
    ]


def _gateway() -> list[Rule]:
    jobs = f"{KEY_ROOT}/learner/jobs"
    assigned = f"{KEY_ROOT}/learner/*/jobs"  # each learner's own: a run goes to its one assignee
    runs = f"{KEY_ROOT}/learner/runs"
    info = f"{KEY_ROOT}/*/info"
    # the gateway sets a run's link_profile on its robots before handing the run out: a link query
    # with a LinkChange payload, answered with the new link (no put on link: that is answered by nothing)
    link = f"{KEY_ROOT}/*/link"
    return [
        Rule("query", ("query",), INGRESS, (jobs, assigned, info, link)),
        Rule("query-reply", ("reply",), EGRESS, (jobs, assigned, info, link)),
        Rule("cancel", ("put",), INGRESS, (f"{runs}/*/cancel",)),
        _publisher(),  # it uses session.put today; a declared publisher must not break silently
        Rule("subscribe", ("declare_subscriber",), INGRESS, (f"{KEY_ROOT}/learner/*/runs/*/status",)),
        Rule("receive", ("put",), EGRESS, (f"{KEY_ROOT}/learner/*/runs/*/status",)),
        *_liveliness_watch(),
    ]


def _observer() -> list[Rule]:
    # watching only: no put anywhere, and no query of link (a query with a payload changes it)
    watched = (f"{KEY_ROOT}/*/camera", f"{KEY_ROOT}/*/state", f"{KEY_ROOT}/learner/runs/*/status")
    asked = (f"{KEY_ROOT}/*/info", f"{KEY_ROOT}/learner/*/alive")
    return [
        Rule("subscribe", ("declare_subscriber",), INGRESS, watched),
        Rule("receive", ("put",), EGRESS, watched),
        Rule("query", ("query",), INGRESS, asked),
        Rule("query-reply", ("reply",), EGRESS, asked),
        *_liveliness_watch(),
    ]


def _operator() -> list[Rule]:
    everything = (f"{KEY_ROOT}/**",)
    return [Rule("all-in", ALL_MESSAGES, INGRESS, everything), Rule("all-out", ALL_MESSAGES, EGRESS, everything)]


def _liveliness_watch() -> list[Rule]:
    learners = (f"{KEY_ROOT}/learner/*",)
    return [Rule("liveliness-watch", LIVELINESS_WATCH, INGRESS, learners),
            Rule("liveliness-tokens", ("liveliness_token",), EGRESS, learners)]


def role_rules(role: str, name: str) -> list[Rule]:
    """The allow rules of identity ``ROLE:NAME`` (``name`` matters for robots and learners only)."""
    parse_common_name(f"{role}:{name}")  # the same checks as issuing
    if role == "robot":
        return _robot(name)
    if role == "learner":
        return _learner(name)
    return {"router": list, "gateway": _gateway, "operator": _operator, "observer": _observer}[role]()


def router_access_control(role: str, identities: Iterable[Identity | str]) -> dict[str, Any]:
    """``access_control(identities)`` for the Zenoh file of an identity of ``role``: a router's only,
    since the router enforces it (in a client's file it would check nothing)."""
    if role != "router":
        raise InputError(f"--acl is for the router's file only, not a {role}'s: access control is enforced "
                         "by the router")
    return access_control(identities)


def access_control(identities: Iterable[Identity | str]) -> dict[str, Any]:
    """The router's ``access_control`` section for these identities, default deny.

    Rule and subject ids are built from common names (``robot:tendril-1/publish``):
    ids cannot contain ``/`` nor names ``:``, so they never collide. A role with
    no identity gets no subject, since Zenoh refuses an empty
    ``cert_common_names`` list.
    """
    by_role: dict[str, list[str]] = {role: [] for role in ROLES}
    for identity in identities:
        cn = identity if isinstance(identity, str) else identity.common_name
        role, name = parse_common_name(cn)
        if name not in by_role[role]:
            by_role[role].append(name)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def add(subject_id: str, common_names: list[str], role_set: list[Rule]) -> None:
        rule_ids = [f"{subject_id}/{rule.suffix}" for rule in role_set]
        rules.extend({"id": rule_id, "messages": list(rule.messages), "flows": [rule.flow],
                      "permission": "allow", "key_exprs": list(rule.key_exprs)}
                     for rule_id, rule in zip(rule_ids, role_set))
        subjects.append({"id": subject_id, "cert_common_names": common_names})
        policies.append({"id": subject_id, "rules": rule_ids, "subjects": [subject_id]})

    for role in ROLES:
        names = by_role[role]
        if role == "router" or not names:
            continue
        if role in PER_IDENTITY_ROLES:
            for name in names:
                add(f"{role}:{name}", [f"{role}:{name}"], role_rules(role, name))
        else:
            add(role, [f"{role}:{name}" for name in names], role_rules(role, names[0]))
    return {"access_control": {"enabled": True, "default_permission": "deny",
                               "rules": rules, "subjects": subjects, "policies": policies}}
