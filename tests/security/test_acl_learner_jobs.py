"""Each learner's own job key, enforced by a real router over mTLS: learner L alone serves
``tendril/learner/L/jobs``, and the gateway alone asks it (the router and sessions of test_acl_router)."""

import time

from tests.security.test_acl_router import QUIET_S, answer, declare, endpoint, pki, replies, serve, sessions  # noqa: F401

ACK = b'{"accepted": "r1", "learner": "l1"}'


def test_only_learner_l_serves_its_own_job_key_and_only_the_gateway_asks_there(sessions, declare):
    l1, l2, gateway = sessions("learner:l1"), sessions("learner:l2"), sessions("gateway:gw")
    jobs = serve(l1, declare, "tendril/learner/l1/jobs", ACK)
    assert answer(gateway, "tendril/learner/l1/jobs", b'{"run_id": "r1"}') == [ACK]
    asked = len(jobs)
    for other in (l2, sessions("observer:o1"), sessions("robot:tendril-1")):
        assert replies(other, "tendril/learner/l1/jobs", b'{"run_id": "r2"}') == []
    assert len(jobs) == asked  # none of those queries reached learner l1

    # another learner, or a robot, declaring l1's job key gets no query there: the gateway hears l1 only
    impostors = [serve(l2, declare, "tendril/learner/l1/jobs", b"impostor"),
                 serve(sessions("robot:tendril-1"), declare, "tendril/learner/l1/jobs", b"robot")]
    time.sleep(QUIET_S)  # their declarations had time to be refused, or to be routed
    assert replies(gateway, "tendril/learner/l1/jobs", b'{"run_id": "r3"}', timeout_s=1.0) == [ACK]
    assert impostors == [[], []]


def test_a_learner_serves_its_own_key_beside_the_shared_one(sessions, declare):
    l2, gateway = sessions("learner:l2"), sessions("gateway:gw")
    own = serve(l2, declare, "tendril/learner/l2/jobs", b'{"accepted": "r4", "learner": "l2"}')
    shared = serve(l2, declare, "tendril/learner/jobs", b'{"accepted": "r5", "learner": "l2"}')
    assert answer(gateway, "tendril/learner/l2/jobs", b"{}") == [b'{"accepted": "r4", "learner": "l2"}']
    assert answer(gateway, "tendril/learner/jobs", b"{}") == [b'{"accepted": "r5", "learner": "l2"}']
    assert own and shared
