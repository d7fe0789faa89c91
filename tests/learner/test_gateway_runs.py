"""Runs end to end: the gateway hands a run to a learner over Zenoh; the policy comes back over REST."""

import subprocess
import threading
import time

import httpx
import pytest

from tendril.api.schemas import RunRequest
from tendril.api.storage import open_registry
from tendril.api.zenoh_dispatch import ZenohDispatcher
from tendril.errors import InputError
from tendril.link import LINK_PROFILES, LinkChange
from tendril.policy_file import PolicyFile
from tendril.processes import ProcessGroup, free_port, start_sim, tendril_command
from tendril.robot_client import RobotClient
from tendril.wire import (
    LEARNER_JOBS_KEY,
    JobAccepted,
    RunStatus,
    TrainJob,
    learner_status_key,
    parse_run_status,
    parse_train_job,
    robot_keys,
    run_status_key,
)
from tendril.zenoh_config import open_session

TOKEN = "test-token"


def wait_healthy(url, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/health", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            time.sleep(0.1)
    raise TimeoutError(f"{url} never became healthy")


@pytest.fixture()
def gateway(endpoint, tmp_path):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = {"TENDRIL_API_TOKEN": TOKEN, "TENDRIL_DB": str(tmp_path / "registry.db")}
    with ProcessGroup(tmp_path / "logs") as group:
        group.start("api", tendril_command("api", "--port", str(port), "--connect", endpoint), env=env)
        wait_healthy(url)
        group.start("learner", tendril_command("learner", "--connect", endpoint, "--runs-dir", str(tmp_path / "runs"),
                                               "--api-url", url), env=env, ready="tendril learner ready")
        yield httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=10)


def finished(client, run_id, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run = client.get(f"/runs/{run_id}").json()
        if run["status"] not in ("queued", "running"):
            return run
        time.sleep(0.2)
    raise TimeoutError(f"run {run_id} still {run['status']}")


def test_a_run_posted_to_the_gateway_trains_and_registers_its_policy(gateway):
    response = gateway.post("/runs", json={"scenario": "planar", "robots": ["clear-1", "clear-2"], "iterations": 300,
                                           "seed": 4, "executions": 2})
    assert response.status_code in (200, 201, 202), response.text
    run = finished(gateway, response.json()["id"])
    assert run["status"] == "succeeded", run
    latest = gateway.get("/deployments/planar/latest").json()  # what a robot fetches by alias
    assert latest["provenance"]["run_id"] == run["id"]
    table = gateway.get(f"/policies/{run['policy_id']}/table").json()
    assert table["actions"] == ["up", "stay", "down", "left", "stay", "right"] and len(table["percent"][0]) == 15

    # a second run warm-starts from the stored policy and names it in its provenance
    warm = gateway.post("/runs", json={"scenario": "planar", "iterations": 50, "seed": 5,
                                       "warm_start": run["policy_id"]})
    warm_run = finished(gateway, warm.json()["id"])
    assert warm_run["status"] == "succeeded", warm_run
    body = gateway.get(f"/policies/{warm_run['policy_id']}/download").json()
    assert body["provenance"]["warm_start_from"] == str(run["policy_id"])
    # no robots named: the learner found those serving planar
    assert set(body["provenance"]["robot"]) <= {"clear-1", "clear-2", "slow-1", "slow-2"}


def test_a_run_nobody_takes_fails_with_a_reason(endpoint, tmp_path):
    port = free_port()
    env = {"TENDRIL_API_TOKEN": TOKEN, "TENDRIL_DB": str(tmp_path / "r.db")}
    with ProcessGroup(tmp_path / "logs") as group:
        group.start("api", tendril_command("api", "--port", str(port), "--connect", endpoint), env=env)
        url = f"http://127.0.0.1:{port}"
        wait_healthy(url)
        client = httpx.Client(base_url=url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=20)
        run = client.post("/runs", json={"scenario": "planar", "robots": ["clear-1"], "iterations": 10}).json()
        assert run["status"] == "failed" and "no learner answered" in run["error"]


def test_deploy_fetches_a_policy_by_alias_and_reaches_the_goal(gateway, endpoint):
    run = gateway.post("/runs", json={"scenario": "planar", "robots": ["clear-1"], "iterations": 800, "seed": 1}).json()
    assert finished(gateway, run["id"])["status"] == "succeeded"
    done = subprocess.run(tendril_command("deploy", "--policy", "latest", "--robot", "clear-2", "--start-state", "0",
                                          "--api-url", str(gateway.base_url), "--connect", endpoint),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.startswith("goal in view:") and "S1 -> " in done.stdout


def test_statuses_that_overtake_the_acknowledgement_still_count_and_only_the_learners(endpoint, tmp_path):
    """A learner that reports before its acknowledgement reaches the gateway loses nothing; a forger
    reporting in the same instant changes nothing."""
    session = open_session("client", connect=[endpoint])

    def fake_learner(query):  # reports first, then acknowledges: the order a fast run can produce
        job = parse_train_job(query.payload.to_bytes())
        for learner, state, error in (("quick-learner", "succeeded", None), ("forger", "failed", "forged")):
            status = RunStatus(run_id=job.run_id, learner=learner, status=state, iteration=10, total=10, error=error)
            session.put(learner_status_key(learner, job.run_id), status.to_json())
        query.reply(LEARNER_JOBS_KEY, JobAccepted(accepted=job.run_id, learner="quick-learner").to_json())

    jobs = session.declare_queryable(LEARNER_JOBS_KEY, fake_learner)
    registry = open_registry(tmp_path / "registry.db")
    dispatcher = ZenohDispatcher(registry, endpoint)
    try:
        run = registry.runs.create(RunRequest(scenario="planar", iterations=10))
        dispatcher.submit(RunRequest(scenario="planar", iterations=10), run.id)
        assert registry.runs.get(run.id).learner == "quick-learner"
        deadline = time.monotonic() + 10
        while registry.runs.get(run.id).status == "queued" and time.monotonic() < deadline:
            time.sleep(0.05)
        done = registry.runs.get(run.id)
        assert (done.status, done.error, done.iteration) == ("succeeded", None, 10)
    finally:
        dispatcher.close()
        jobs.undeclare()
        session.close()
        registry.close()


def test_the_job_carries_the_requests_run_fields_as_they_are(endpoint, tmp_path):
    """What POST /runs accepted is what the learner is sent: the shared fields, link_profile among them,
    which the gateway has set on each of the run's robots before the job goes out."""
    session = open_session("client", connect=[endpoint])
    robots = ["carried-2", "carried-1"]  # stand-ins answering on their link keys only
    seen = []  # (who, what it was sent), in the order it arrived

    def fake_robot(robot):
        def on_link(query):
            seen.append((robot, LinkChange.model_validate_json(query.payload.to_bytes())))
            query.reply(robot_keys(robot).link, LINK_PROFILES["lan"].to_json())
        return on_link

    def fake_learner(query):
        seen.append(("learner", parse_train_job(query.payload.to_bytes())))
        query.reply(LEARNER_JOBS_KEY, JobAccepted(accepted=seen[-1][1].run_id, learner="fake").to_json())

    served = [session.declare_queryable(robot_keys(robot).link, fake_robot(robot)) for robot in robots]
    served.append(session.declare_queryable(LEARNER_JOBS_KEY, fake_learner))
    registry = open_registry(tmp_path / "registry.db")
    dispatcher = ZenohDispatcher(registry, endpoint)
    try:
        request = RunRequest(scenario="planar", robots=robots, iterations=70, seed=9, executions=3,
                             link_profile="lan")
        run = registry.runs.create(request)
        dispatcher.submit(request, run.id)
        assert seen[:2] == [(robot, LinkChange(profile="lan")) for robot in robots]
        (who, job), = seen[2:]
        assert who == "learner"
        assert job.run_fields() == request.run_fields() and job.link_profile == "lan"
        assert (job.run_id, job.scenario, job.theta0, job.warm_start_from) == (run.id, "planar", None, None)
    finally:
        dispatcher.close()
        for entity in served:
            entity.undeclare()
        session.close()
        registry.close()


def test_a_run_whose_robot_does_not_take_its_link_profile_is_not_handed_out(endpoint, tmp_path):
    """The gateway sets a run's link_profile before handing the run out: a robot that does not answer on
    its link key fails the run at once, named in the reason, and no learner is sent the job."""
    session = open_session("client", connect=[endpoint])
    sent = []

    def fake_learner(query):
        sent.append(parse_train_job(query.payload.to_bytes()))
        query.reply(LEARNER_JOBS_KEY, JobAccepted(accepted=sent[-1].run_id, learner="fake").to_json())

    jobs = session.declare_queryable(LEARNER_JOBS_KEY, fake_learner)
    registry = open_registry(tmp_path / "registry.db")
    dispatcher = ZenohDispatcher(registry, endpoint, job_timeout_s=1.0)
    try:
        request = RunRequest(scenario="planar", robots=["absent-1"], iterations=10, link_profile="lan")
        run = registry.runs.create(request)
        with pytest.raises(RuntimeError, match=r"robot 'absent-1' does not answer on tendril/absent-1/link, "
                                               r"so its link cannot be set to 'lan'"):
            dispatcher.submit(request, run.id)
        assert sent == []
    finally:
        dispatcher.close()
        jobs.undeclare()
        session.close()
        registry.close()


def test_a_job_whose_robots_report_another_link_fails_and_the_learner_changes_none(endpoint, session, tmp_path):
    """A learner never changes a link (access control denies it): sent a job whose link_profile its robots do
    not report, it fails the run, naming the robot; one whose robots report it trains and records it."""
    robots = ["clear-1", "clear-2"]  # their link is the default, none

    def links():
        found = []
        for robot in robots:
            with RobotClient(session, robot) as client:
                found.append(client.link())
        return found

    def run_job(job):
        done, statuses = threading.Event(), []

        def on_status(sample):
            statuses.append(RunStatus.model_validate_json(sample.payload.to_bytes()))
            if statuses[-1].status != "running":
                done.set()

        watcher = session.declare_subscriber(run_status_key(job.run_id), on_status)
        try:
            replies = list(session.get(LEARNER_JOBS_KEY, payload=job.to_json(), timeout=5.0))
            assert replies and replies[0].ok is not None, replies
            assert done.wait(60), statuses
        finally:
            watcher.undeclare()
        return statuses[-1]

    assert links() == [LINK_PROFILES["none"]] * 2
    with ProcessGroup(tmp_path / "logs") as group:
        group.start("learner", tendril_command("learner", "--connect", endpoint, "--runs-dir", str(tmp_path / "runs")),
                    env={"TENDRIL_LEARNER_ID": "link-checker"}, ready="tendril learner ready")
        on_lan = run_job(TrainJob(run_id="asks-lan", scenario="planar", robots=robots, iterations=20,
                                  link_profile="lan"))
        assert on_lan.status == "failed", on_lan
        assert on_lan.error == ("robot 'clear-1' has link 'none', the run asks for 'lan'; the gateway sets it when "
                                "it hands the run out")
        assert links() == [LINK_PROFILES["none"]] * 2  # the learner left them as they were
        on_none = run_job(TrainJob(run_id="asks-none", scenario="planar", robots=robots, iterations=20,
                                   link_profile="none"))
        assert on_none.status == "succeeded", on_none
        policy = PolicyFile.model_validate_json((tmp_path / "runs" / "asks-none" / "policy.json").read_text())
        assert policy.provenance.link_profile == "none"


def test_a_runs_link_profile_is_set_on_its_robots_and_recorded(gateway, endpoint, session, tmp_path):
    """link_profile goes POST /runs -> the gateway, which sets it on each of the run's robots before it hands the
    run out -> TrainJob -> learner, which checks that every robot reports it; a run that names none leaves their
    links alone. The provenance names the link the run had."""
    robots = ["linked-1", "linked-2"]

    def links():
        found = []
        for robot in robots:
            with RobotClient(session, robot) as client:
                found.append(client.link())  # a query without a change only reads the link
        return found

    def provenance(run):
        return gateway.get(f"/policies/{run['policy_id']}").json()["policy"]["provenance"]

    with ProcessGroup(tmp_path / "robots") as group:
        start_sim(group, endpoint, robots, link_args=("--link-profile", "gateway-fast"), name="linked")
        as_they_are = gateway.post("/runs", json={"scenario": "planar", "robots": robots, "iterations": 20}).json()
        assert as_they_are["request"]["link_profile"] is None
        run = finished(gateway, as_they_are["id"])
        assert run["status"] == "succeeded", run
        assert provenance(run)["link_profile"] == "gateway-fast"
        assert links() == [LINK_PROFILES["gateway-fast"]] * 2

        on_lan = gateway.post("/runs", json={"scenario": "planar", "robots": robots, "iterations": 20,
                                             "link_profile": "lan"}).json()
        assert on_lan["request"]["link_profile"] == "lan"
        run = finished(gateway, on_lan["id"])
        assert run["status"] == "succeeded", run
        assert provenance(run)["link_profile"] == "lan"
        assert links() == [LINK_PROFILES["lan"]] * 2  # both robots, though one execution ran on one of them


def test_a_finished_runs_theta_ends_at_its_policys_and_their_pages_link_each_other(gateway):
    """The learner reports theta with its progress; the gateway keeps it with the run, and its last point is
    the policy's theta, which the success status carries."""
    run = gateway.post("/runs", json={"scenario": "planar", "robots": ["clear-1", "clear-2"], "iterations": 400,
                                      "seed": 6, "executions": 2}).json()
    done = finished(gateway, run["id"])
    assert done["status"] == "succeeded", done
    theta = gateway.get(f"/runs/{run['id']}/theta").json()
    policy = gateway.get(f"/policies/{done['policy_id']}").json()["policy"]
    assert theta["iterations"][-1] == 800 and theta["theta"] == pytest.approx(policy["theta"])
    assert theta["iterations"] == sorted(theta["iterations"]) and len(theta["theta_history"]) <= 500
    run_page = gateway.get(f"/ui/runs/{run['id']}").text
    assert f'href="/ui/policies/{done["policy_id"]}"' in run_page and run_page.count('class="theta-line"') == 3
    assert f'href="/ui/runs/{run["id"]}"' in gateway.get(f"/ui/policies/{done['policy_id']}").text


def test_a_run_in_progress_shows_live_on_its_page_in_a_real_browser(gateway, tmp_path):
    """A real learner on real robots: the runs page lists the run as running; on the run's page its progress
    and theta curves grow from the learner's own statuses while it trains, without a reload; cancelled, the
    page says so."""
    from playwright.sync_api import expect, sync_playwright
    from tests.api.test_web import launch, screenshot_path

    run = gateway.post("/runs", json={"scenario": "planar", "robots": ["clear-1", "clear-2"], "iterations": 200_000,
                                      "seed": 2, "executions": 2}).json()  # hours of work: still going when looked at
    try:
        deadline = time.monotonic() + 60
        while len(gateway.get(f"/runs/{run['id']}/theta").json()["iterations"]) < 2:
            assert time.monotonic() < deadline, gateway.get(f"/runs/{run['id']}").json()
            time.sleep(0.2)
        with sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.goto(f"{gateway.base_url}/ui/runs")
            row = page.locator(f'tr[data-run="{run["id"]}"]')
            expect(row.locator(".status")).to_have_text("running")
            assert page.evaluate("document.documentElement.scrollWidth") <= 1200
            row.locator("a").first.click()
            page.wait_for_url(f"**/ui/runs/{run['id']}")
            page.evaluate("window.sameDocument = true")  # gone if the page reloads
            points = "document.querySelector('#run-theta polyline').getAttribute('points').trim().split(' ').length"
            before, done_before = page.evaluate(points), page.locator("#live-run .progress").get_attribute("aria-valuenow")
            page.wait_for_function(f"{points} > {before}", timeout=20_000)
            expect(page.locator("#live-run .progress")).not_to_have_attribute("aria-valuenow", done_before)
            assert page.evaluate("window.sameDocument") is True and page.locator("#run-theta polyline").count() == 3
            page.screenshot(path=str(screenshot_path(tmp_path, "run_training")), full_page=True)
            assert gateway.post(f"/runs/{run['id']}/cancel").json()["status"] == "cancelled"
            expect(page.locator("#live-run .status")).to_have_text("cancelled", timeout=10_000)
            # the status shows first; then the page reloads once, to show how the run ended
            page.wait_for_function("window.sameDocument === undefined", timeout=10_000)
            browser.close()
    finally:
        gateway.post(f"/runs/{run['id']}/cancel")  # the robots are shared with the other tests


STATUS = b'{"run_id": "r1", "learner": "l1", "status": "running", "iteration": 3, "total": 10'


def test_a_status_may_carry_theta_and_one_from_before_theta_stays_valid():
    assert parse_run_status(STATUS + b"}").theta is None  # what learners sent before theta
    assert parse_run_status(STATUS + b', "theta": [0.5, 6, -10.25]}').theta == (0.5, 6.0, -10.25)
    assert parse_run_status(STATUS + b', "theta": [0.5, 6, -10.25, -4]}').theta == (0.5, 6.0, -10.25, -4.0)  # with dC


@pytest.mark.parametrize("theta, says", [
    ('["0.5", 1, 2]', "0: Input should be a valid number"), ("[true, 1, 2]", "0: Input should be a valid number"),
    ("[NaN, 1, 2]", "finite number"), ("[1e999, 1, 2]", "finite number"), ("[1, 2]", "Field required"),
    ("[1, 2, 3, 4, 5]", "at most 4 items"),
])
def test_a_status_whose_theta_is_not_three_or_four_finite_numbers_is_refused(theta, says):
    with pytest.raises(InputError, match=says):
        parse_run_status(STATUS + f', "theta": {theta}}}'.encode())
