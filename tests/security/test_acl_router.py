"""The generated access control, enforced by a real Zenoh router over mTLS, role by role.

One router (a subprocess opened from Python, listening on tls/127.0.0.1 with
mTLS and the ACL of every identity below) serves the whole module; clients are
sessions of this process, one per certificate. Puts are asynchronous, so a
denied put is sent *before* an allowed marker on the same receiver: once the
marker has arrived (and a short quiet window has passed) the denied put would
have arrived too, had the router let it through. Allowed traffic goes through
declared publishers where the project's services use them: such a publisher
sends only once the router has told it of a matching subscriber.
"""

import json
import socket
import subprocess
import sys
import threading
import time
import uuid

import pytest
import zenoh

from tendril.security import acl, certs
from tendril.zenoh_config import merge

IDENTITIES = [("router", "main"), ("robot", "tendril-1"), ("robot", "tendril-2"), ("learner", "l1"),
              ("learner", "l2"), ("gateway", "gw"), ("observer", "o1"), ("operator", "op")]
WAIT_S = 2.0  # an allowed message arrives well within this
QUIET_S = 0.5  # after the marker, how long a denied message has to show up
ROUTER_SCRIPT = (
    "import sys, zenoh\n"
    "session = zenoh.open(zenoh.Config.from_file(sys.argv[1]))\n"
    "print('ready', flush=True)\n"
    "sys.stdin.read()  # until the test closes our stdin\n"
    "session.close()\n"
)


def free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def base_config(mode, endpoints):
    side = "listen" if mode == "router" else "connect"
    return {"mode": mode, side: {"endpoints": endpoints}, "scouting": {"multicast": {"enabled": False}}}


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    directory = tmp_path_factory.mktemp("pki")
    certs.init_ca(directory)
    for role, name in IDENTITIES:
        certs.issue(directory, role, name)
    return directory


@pytest.fixture(scope="module")
def endpoint(pki):
    port = free_port()
    config = merge(merge(base_config("router", [f"tls/127.0.0.1:{port}"]),
                         certs.tls_config(pki, "router:main", listen=True)),
                   acl.access_control(certs.identities(pki)))
    path = certs.write_zenoh_config(pki / "router.json5", config)
    router = subprocess.Popen([sys.executable, "-c", ROUTER_SCRIPT, str(path)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    ready = threading.Timer(20, router.kill)  # a router that neither starts nor fails must not hang the suite
    ready.start()
    line = router.stdout.readline()
    ready.cancel()
    if line.strip() != b"ready":
        router.kill()
        pytest.fail(f"the router did not start: {router.stderr.read().decode()[-2000:]}")
    yield f"tls/127.0.0.1:{port}"
    router.stdin.close()
    try:
        router.wait(timeout=10)
    except subprocess.TimeoutExpired:
        router.kill()


@pytest.fixture(scope="module")
def sessions(pki, endpoint):
    opened = {}

    def session(common_name, tag=""):
        """The session of that certificate; another ``tag`` opens another session with it."""
        if (common_name, tag) not in opened:
            config = merge(base_config("client", [endpoint]), certs.tls_config(pki, common_name, listen=False))
            opened[common_name, tag] = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
        return opened[common_name, tag]

    yield session
    for opened_session in opened.values():  # before the router stops: a session left open hangs the exit
        opened_session.close()


@pytest.fixture()
def declare():
    """Declares entities for one test and undeclares them after, so tests share sessions, not subscribers."""
    entities = []

    def keep(entity):
        entities.append(entity)
        return entity

    yield keep
    for entity in entities:
        entity.undeclare()


class Inbox:
    """Payloads received by one or more subscribers, with waiting."""

    def __init__(self):
        self.received = []
        self.changed = threading.Condition()

    def __call__(self, sample):
        with self.changed:
            self.received.append((str(sample.key_expr), sample.payload.to_bytes()))
            self.changed.notify_all()

    def payloads(self):
        with self.changed:
            return [payload for _, payload in self.received]

    def wait_for(self, payload, timeout_s=WAIT_S):
        with self.changed:
            return self.changed.wait_for(lambda: any(p == payload for _, p in self.received), timeout_s)


def publisher(session, declare, key):
    """put() of a declared publisher, as the project's robot, RobotClient and learner use."""
    return declare(session.declare_publisher(key)).put


def subscribe(session, declare, *keys):
    inbox = Inbox()
    for key in keys:
        declare(session.declare_subscriber(key, inbox))
    return inbox


def deliver(inbox, put):
    """put(payload) until the inbox has it (the subscriber's declaration travels on its own); the payload."""
    payload = uuid.uuid4().hex.encode()
    deadline = time.monotonic() + WAIT_S
    while True:
        put(payload)
        if inbox.wait_for(payload, 0.1):
            return payload
        assert time.monotonic() < deadline, "an allowed put never arrived"


def assert_denied(inboxes, denied_puts, marker_put):
    """Every put in ``denied_puts`` stays away from each inbox while an allowed marker sent after them arrives."""
    for inbox in inboxes:
        deliver(inbox, marker_put)  # each subscriber's path is established
    denied = []
    for put in denied_puts:
        denied.append(uuid.uuid4().hex.encode())
        put(denied[-1])
    marker = uuid.uuid4().hex.encode()
    marker_put(marker)
    assert all(inbox.wait_for(marker) for inbox in inboxes), "the marker sent after the denied puts never arrived"
    time.sleep(QUIET_S)
    for inbox in inboxes:
        assert not set(denied) & set(inbox.payloads()), "a denied put was delivered"


def replies(session, key, payload=None, timeout_s=QUIET_S):
    return [reply.ok.payload.to_bytes() for reply in session.get(key, payload=payload, timeout=timeout_s)
            if reply.ok is not None]


def answer(session, key, payload, timeout_s=WAIT_S):
    """The replies to a query that must be answered, asked again until the queryable is routed."""
    deadline = time.monotonic() + timeout_s
    while not (got := replies(session, key, payload, timeout_s=0.3)):
        assert time.monotonic() < deadline, f"no reply on {key}"
    return got


def serve(session, declare, key, body):
    queries = []

    def on_query(query):
        queries.append(str(query.key_expr))
        query.reply(key, body)

    declare(session.declare_queryable(key, on_query))
    return queries


def test_the_rules_are_per_robot_and_learner_and_per_role_otherwise(pki):
    section = acl.access_control([*certs.identities(pki), "robot:tendril-1"])["access_control"]
    assert section["enabled"] is True and section["default_permission"] == "deny"
    assert [(s["id"], s["cert_common_names"]) for s in section["subjects"]] == [
        ("robot:tendril-1", ["robot:tendril-1"]), ("robot:tendril-2", ["robot:tendril-2"]),
        ("learner:l1", ["learner:l1"]), ("learner:l2", ["learner:l2"]), ("gateway", ["gateway:gw"]),
        ("operator", ["operator:op"]), ("observer", ["observer:o1"])]
    rule_ids = [rule["id"] for rule in section["rules"]]
    assert len(rule_ids) == len(set(rule_ids))
    assert all(set(p["rules"]) <= set(rule_ids) for p in section["policies"])
    robot_keys = {k for r in section["rules"] if r["id"].startswith("robot:tendril-2/") for k in r["key_exprs"]}
    assert {k for k in robot_keys if "tendril-1" in k} == set()
    assert acl.access_control([])["access_control"]["subjects"] == []


def test_without_a_certificate_of_this_ca_nothing_connects(pki, endpoint, tmp_path):
    port = endpoint.rsplit(":", 1)[1]
    no_client_cert = merge(base_config("client", [endpoint]), {"transport": {"link": {"tls": {
        "root_ca_certificate": str(pki / "ca.crt")}}}})
    plain_tcp = base_config("client", [f"tcp/127.0.0.1:{port}"])
    stranger_ca = tmp_path / "stranger"
    certs.init_ca(stranger_ca)
    certs.issue(stranger_ca, "operator", "op")  # the right name, from the wrong CA
    stranger = merge(base_config("client", [endpoint]), certs.tls_config(stranger_ca, "operator:op", listen=False))
    for config in (no_client_cert, plain_tcp, stranger):
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh.Config.from_json5(json.dumps(config))).close()


def test_a_certificate_without_rules_gets_nothing(sessions, declare):
    robot, router_cert, operator = sessions("robot:tendril-1"), sessions("router:main"), sessions("operator:op")
    unruled = subscribe(router_cert, declare, "tendril/tendril-1/camera")
    watched = subscribe(operator, declare, "tendril/tendril-1/camera")
    marker = deliver(watched, lambda p: robot.put("tendril/tendril-1/camera", p))
    time.sleep(QUIET_S)
    assert marker not in unruled.payloads()
    assert replies(router_cert, "tendril/*/info") == []


def test_an_observer_watches_but_cannot_command_or_change_a_link(sessions, declare):
    robot, observer, learner = sessions("robot:tendril-1"), sessions("observer:o1"), sessions("learner:l1")
    everywhere = subscribe(observer, declare, "tendril/*/camera")  # the router names it so to the publisher
    deliver(everywhere, publisher(robot, declare, "tendril/tendril-1/camera"))
    # nor can it read a learner's commands, and with them the run id that owns the robot
    sniffer = subscribe(sessions("observer:o1", "sniffer"), declare, "tendril/tendril-1/cmd")
    commands = subscribe(robot, declare, "tendril/tendril-1/cmd", "tendril/tendril-1/link")
    deliver(commands, publisher(learner, declare, "tendril/tendril-1/cmd"))
    time.sleep(QUIET_S)
    assert sniffer.payloads() == [], "the observer read a learner's commands"
    assert_denied([commands], [lambda p: observer.put("tendril/tendril-1/cmd", p),
                               lambda p: observer.put("tendril/tendril-1/link", p)],
                  marker_put=publisher(learner, declare, "tendril/tendril-1/cmd"))
    link_queries = serve(robot, declare, "tendril/tendril-1/link", b'{"profile": "none"}')
    assert answer(sessions("operator:op"), "tendril/tendril-1/link", b'{"loss": 0.5}') == [b'{"profile": "none"}']
    asked = len(link_queries)
    assert replies(observer, "tendril/tendril-1/link", b'{"loss": 0.5}') == []
    assert len(link_queries) == asked  # the observer's query never reached the robot


def test_a_subscriber_wider_than_its_rules_is_refused_as_a_whole(sessions, declare):
    robot, observer = sessions("robot:tendril-1"), sessions("observer:o1")
    # its own session: a session hands what it receives to all its matching subscribers,
    # so a wide one beside an allowed narrow one would get the narrow one's samples
    everything = subscribe(sessions("observer:o1", "wide"), declare, "tendril/**")
    camera = subscribe(observer, declare, "tendril/tendril-1/camera")
    marker = deliver(camera, publisher(robot, declare, "tendril/tendril-1/camera"))
    time.sleep(QUIET_S)
    assert marker not in everything.payloads()


def test_a_robot_speaks_only_for_itself(sessions, declare):
    robot1, learner = sessions("robot:tendril-1"), sessions("learner:l1")
    cameras = subscribe(learner, declare, "tendril/tendril-1/camera", "tendril/tendril-2/camera")
    sniffer = subscribe(sessions("operator:op"), declare, "tendril/**")  # sees all the router lets in
    assert_denied([cameras, sniffer], [publisher(robot1, declare, "tendril/tendril-2/camera"),
                                       lambda p: robot1.put("tendril/tendril-2/state", p)],
                  marker_put=publisher(robot1, declare, "tendril/tendril-1/camera"))
    # nor can it listen to another robot's commands
    eavesdrop = subscribe(robot1, declare, "tendril/tendril-2/cmd")
    own = subscribe(robot1, declare, "tendril/tendril-1/cmd")
    marker = deliver(own, publisher(learner, declare, "tendril/tendril-1/cmd"))
    learner.put("tendril/tendril-2/cmd", b"for tendril-2")
    learner.put("tendril/tendril-1/cmd", marker + b"-again")
    assert own.wait_for(marker + b"-again")
    time.sleep(QUIET_S)
    assert eavesdrop.payloads() == []


def test_robots_answer_discovery_and_only_for_themselves(sessions, declare):
    robot1, robot2 = sessions("robot:tendril-1"), sessions("robot:tendril-2")
    serve(robot1, declare, "tendril/tendril-1/info", b"tendril-1")
    serve(robot2, declare, "tendril/tendril-2/info", b"tendril-2")
    impostor = serve(robot1, declare, "tendril/tendril-2/link", b"impostor")
    both = [b"tendril-1", b"tendril-2"]
    for asker in ("learner:l1", "gateway:gw", "observer:o1"):
        deadline = time.monotonic() + WAIT_S
        while sorted(found := replies(sessions(asker), "tendril/*/info", timeout_s=0.3)) != both:
            assert time.monotonic() < deadline, f"{asker} found only {found}"
    assert answer(robot1, "tendril/tendril-1/info", None) == [b"tendril-1"]  # tendril health sim
    assert replies(robot1, "tendril/tendril-2/info") == []
    assert replies(sessions("operator:op"), "tendril/tendril-2/link") == [] and impostor == []


def test_a_learner_commands_robots_but_never_touches_a_link(sessions, declare):
    robot, learner = sessions("robot:tendril-1"), sessions("learner:l1")
    commands = subscribe(robot, declare, "tendril/tendril-1/cmd", "tendril/tendril-1/link")
    assert_denied([commands], [lambda p: learner.put("tendril/tendril-1/link", p)],
                  marker_put=publisher(learner, declare, "tendril/tendril-1/cmd"))
    link_queries = serve(robot, declare, "tendril/tendril-1/link", b'{"profile": "none"}')
    answer(sessions("operator:op"), "tendril/tendril-1/link", None)
    asked = len(link_queries)
    assert replies(learner, "tendril/tendril-1/link", b'{"profile": "gateway"}') == []
    assert len(link_queries) == asked
    camera = subscribe(learner, declare, "tendril/tendril-1/camera")
    deliver(camera, publisher(robot, declare, "tendril/tendril-1/camera"))


def test_the_gateway_changes_a_link_by_query_but_an_observer_cannot(sessions, declare):
    """The gateway sets a run's link_profile on its robots before handing the run out, with a link query
    carrying a LinkChange, answered with the new link; a put on link, answered by nothing, stays denied
    to it. An observer's link query never reaches the robot."""
    robot, gateway, observer = sessions("robot:tendril-1"), sessions("gateway:gw"), sessions("observer:o1")
    link_queries = serve(robot, declare, "tendril/tendril-1/link", b'{"profile": "lan"}')
    assert answer(gateway, "tendril/tendril-1/link", b'{"profile": "lan"}') == [b'{"profile": "lan"}']
    assert link_queries and set(link_queries) == {"tendril/tendril-1/link"}
    asked = len(link_queries)
    assert replies(observer, "tendril/tendril-1/link", b'{"profile": "gateway"}') == []
    assert len(link_queries) == asked  # the observer's query never reached the robot
    links = subscribe(robot, declare, "tendril/tendril-1/link")
    operator = sessions("operator:op")
    assert_denied([links], [lambda p: gateway.put("tendril/tendril-1/link", p)],
                  marker_put=lambda p: operator.put("tendril/tendril-1/link", p))


def test_only_the_gateway_hands_out_and_cancels_runs(sessions, declare):
    learner, gateway, observer = sessions("learner:l1"), sessions("gateway:gw"), sessions("observer:o1")
    # impostors serving the jobs key would receive each job (and its warm-start theta) and acknowledge it
    impostors = [serve(sessions(who, "impostor"), declare, "tendril/learner/jobs", b'{"accepted": "fake"}')
                 for who in ("observer:o1", "robot:tendril-1", "gateway:gw")]
    jobs = serve(learner, declare, "tendril/learner/jobs", b'{"accepted": "r1"}')
    assert answer(gateway, "tendril/learner/jobs", b'{"run_id": "r1"}') == [b'{"accepted": "r1"}']
    assert impostors == [[], [], []], "a non-learner was handed a job"
    asked = len(jobs)
    assert replies(observer, "tendril/learner/jobs", b'{"run_id": "r2"}') == []
    assert replies(sessions("learner:l2"), "tendril/learner/jobs", b'{"run_id": "r3"}') == []
    assert replies(sessions("robot:tendril-1"), "tendril/learner/jobs", b'{"run_id": "r4"}') == []
    assert len(jobs) == asked  # none of those queries reached the learner
    cancels = subscribe(learner, declare, "tendril/learner/runs/*/cancel")
    assert_denied([cancels], [lambda p: observer.put("tendril/learner/runs/r1/cancel", p),
                            lambda p: sessions("learner:l2").put("tendril/learner/runs/r1/cancel", p)],
                  marker_put=lambda p: gateway.put("tendril/learner/runs/r1/cancel", p))


def test_a_learner_reports_only_under_its_own_id(sessions, declare):
    learner, gateway = sessions("learner:l1"), sessions("gateway:gw")
    believed = subscribe(gateway, declare, "tendril/learner/*/runs/*/status")  # the gateway's subscriber
    assert_denied([believed], [lambda p: sessions("learner:l2").put("tendril/learner/l1/runs/r1/status", p),
                               lambda p: sessions("observer:o1").put("tendril/learner/l1/runs/r1/status", p)],
                  marker_put=publisher(learner, declare, "tendril/learner/l1/runs/r1/status"))


def test_only_learners_report_run_status(sessions, declare):
    learner, gateway, observer = sessions("learner:l1"), sessions("gateway:gw"), sessions("observer:o1")
    status = subscribe(sessions("operator:op"), declare, "tendril/learner/runs/*/status")
    watching = subscribe(observer, declare, "tendril/learner/runs/*/status")
    # the denied senders are other sessions than the receivers: a session's own subscribers get its
    # puts inside the session, where no router can drop them
    other_gateway, other_observer = sessions("gateway:gw", "sender"), sessions("observer:o1", "sender")
    assert_denied([status, watching], [lambda p: other_gateway.put("tendril/learner/runs/r1/status", p),
                                       lambda p: other_observer.put("tendril/learner/runs/r1/status", p),
                                       lambda p: sessions("robot:tendril-1").put("tendril/learner/runs/r1/status", p)],
                  marker_put=publisher(learner, declare, "tendril/learner/runs/r1/status"))


def test_learners_are_seen_alive_by_query_and_by_liveliness(sessions, declare):
    learner, gateway, observer = sessions("learner:l1"), sessions("gateway:gw"), sessions("observer:o1")
    serve(learner, declare, "tendril/learner/l1/alive", b'{"learner": "l1", "runs": 0}')
    assert answer(observer, "tendril/learner/*/alive", None) == [b'{"learner": "l1", "runs": 0}']
    assert answer(learner, "tendril/learner/l1/alive", None)  # tendril health learner
    assert replies(gateway, "tendril/learner/l1/alive") == []  # the gateway has no business there
    joined = []
    # history: the token may reach the router before the subscriber's interest does
    declare(gateway.liveliness().declare_subscriber("tendril/learner/*", lambda s: joined.append(str(s.key_expr)),
                                                    history=True))
    declare(learner.liveliness().declare_token("tendril/learner/l1"))
    declare(learner.liveliness().declare_token("tendril/learner/l2"))  # another learner's name
    declare(sessions("robot:tendril-1").liveliness().declare_token("tendril/learner/fake"))

    def alive(session):
        tokens = session.liveliness().get("tendril/learner/*", timeout=QUIET_S)
        return sorted(str(r.ok.key_expr) for r in tokens if r.ok)

    deadline = time.monotonic() + WAIT_S
    while "tendril/learner/l1" not in joined:
        assert time.monotonic() < deadline, "the gateway never saw the learner's token"
        time.sleep(0.05)
    time.sleep(QUIET_S)  # the denied tokens were declared with or after l1's
    assert alive(gateway) == alive(observer) == ["tendril/learner/l1"]
    assert joined == ["tendril/learner/l1"]
