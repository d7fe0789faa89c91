"""The runs' pages, and the theta a run's learner reports: stored bounded, served as JSON, drawn live."""

import re

import numpy as np
import pytest
from tests.api.test_web import launch, screenshot_path, upload
from tests.helpers.gateway import AUTH, free_port, gateway_process, train_policy
from playwright.sync_api import expect, sync_playwright

from tendril.api.schemas import RunRequest
from tendril.api.storage import open_registry
from tendril.api.storage.runs import MAX_THETA_POINTS, kept_theta_points

PLANAR_RUN = RunRequest(scenario="planar", robots=["tendril-1", "tendril-2"], iterations=3000, executions=2)


def theta_at(iteration: int) -> tuple[float, float, float]:
    """A made-up but smooth mean theta, so that a stored point can be checked against its iteration."""
    t = iteration / 6000
    return (0.4 * (1 - np.exp(-3 * t)), 6 * t, -9 * t)


def test_a_runs_theta_points_stay_bounded_and_even_however_long_it_runs():
    kept: set[int] = set()
    for iteration in range(3, 10_000_000, 4999):  # a report every ~5000 iterations of a 10^7 run
        kept = kept_theta_points(sorted(kept | {iteration}))
        assert len(kept) <= MAX_THETA_POINTS
    points = sorted(kept)
    assert points[0] == 3 and points[-1] == iteration  # the first report and the newest stay
    gaps = np.diff(points[:-1])  # the newest point sits wherever the learner is now
    assert len(points) > MAX_THETA_POINTS // 2 and gaps.max() <= 2 * gaps.min() + 5000  # even, not crowded at one end


def test_the_store_keeps_what_the_learner_reported_thinned(tmp_path):
    registry = open_registry(tmp_path / "registry.db")
    run = registry.runs.create(PLANAR_RUN)
    assert registry.runs.theta_history(run.id) == ([], [])
    reported = list(range(1, 6001, 5))  # 1200 reports: more than the store keeps
    for iteration in reported:
        registry.runs.report_progress(run.id, iteration, 6000, theta_at(iteration))
    registry.runs.report_progress(run.id, 6000, 6000)  # a report without theta adds none
    iterations, history = registry.runs.theta_history(run.id)
    assert len(iterations) <= MAX_THETA_POINTS and iterations == sorted(iterations)
    assert iterations[0] == 1 and iterations[-1] == 5996 and set(iterations) <= set(reported)
    assert history == [pytest.approx(theta_at(i)) for i in iterations]
    stored = registry.db.read("SELECT count(*) FROM run_theta WHERE run_id = ?", (run.id,))[0][0]
    assert stored == len(iterations)  # thinned in the file too, not only in the answer
    registry.runs.finish(run.id, None, "stopped")
    assert registry.runs.report_progress(run.id, 6000, 6000, (1.0, 2.0, 3.0)) is False
    assert registry.runs.theta_history(run.id)[0] == iterations  # a late report adds nothing
    registry.close()


@pytest.mark.parametrize("theta", [(1.0, float("nan"), 0.0), (float("inf"), 0.0, 0.0), (1.0, 2.0)])
def test_a_theta_that_is_not_three_finite_numbers_is_refused(tmp_path, theta):
    registry = open_registry(tmp_path / "registry.db")
    run = registry.runs.create(PLANAR_RUN)
    with pytest.raises(ValueError, match="3 finite numbers"):
        registry.runs.report_progress(run.id, 1, 10, theta)
    assert registry.runs.get(run.id).status == "queued"  # refused whole: no progress either
    registry.close()


def test_get_runs_theta_names_four_components_when_the_run_learns_dc(client):
    runs = client.app.state.registry.runs
    run = runs.create(PLANAR_RUN)
    runs.report_progress(run.id, 100, 6000, (1.0, 2.0, -3.0, -0.5))
    body = client.get(f"/runs/{run.id}/theta").json()
    assert body["components"] == ["dI_avg", "dS_obj", "B", "dC"] and body["theta"] == [1.0, 2.0, -3.0, -0.5]


def test_get_runs_theta_serves_the_reported_history(client):
    runs = client.app.state.registry.runs
    run = runs.create(PLANAR_RUN)
    assert client.get(f"/runs/{run.id}/theta").json() == {"components": ["dI_avg", "dS_obj", "B"], "theta": None,
                                                          "theta_history": [], "iterations": []}
    for iteration in (100, 200, 300):
        runs.report_progress(run.id, iteration, 6000, theta_at(iteration))
    body = client.get(f"/runs/{run.id}/theta").json()
    assert body["iterations"] == [100, 200, 300] and body["theta"] == pytest.approx(theta_at(300))
    assert body["theta_history"] == [pytest.approx(theta_at(i)) for i in (100, 200, 300)]
    assert client.get(f"/runs/{run.id}").json()["progress"] == {"iteration": 300, "total": 6000}  # unchanged form
    missing = client.get("/runs/nope/theta")
    assert missing.status_code == 404 and "no run with id 'nope'" in missing.json()["detail"]


def test_run_theta_and_the_run_pages_take_the_read_token_when_reads_do(make_client):
    client = make_client(api_read_token_required=True)
    run = client.app.state.registry.runs.create(PLANAR_RUN)
    for path in (f"/runs/{run.id}/theta", "/ui/runs", f"/ui/runs/{run.id}", f"/ui/runs/{run.id}/theta.svg"):
        assert client.get(path).status_code == 401, path
        assert client.get(path, headers=AUTH).status_code == 200, path


def seed_runs(registry) -> dict:
    """A policy and a run of every status, as a gateway's learners leave them."""
    ids = {}
    for status in ("queued", "running", "succeeded", "failed", "cancelled"):
        run = registry.runs.create(PLANAR_RUN)
        ids[status] = run.id
        if status != "queued":
            for iteration in range(100, 3001, 100):
                registry.runs.report_progress(run.id, iteration, 6000, theta_at(iteration))
        if status == "succeeded":
            meta, _ = registry.policies.add(train_policy(iterations=300, run_id=run.id))
            registry.runs.finish(run.id, meta.id, None)
            ids["policy"] = meta.id
        elif status == "failed":
            registry.runs.finish(run.id, None, '<img src=x onerror="window.pwned=1"> robot clear-1 stopped answering')
        elif status == "cancelled":
            registry.runs.cancel(run.id)
    return ids


def test_the_runs_page_lists_each_run_with_status_progress_and_policy(client):
    ids = seed_runs(client.app.state.registry)
    html = client.get("/ui/runs").text
    rows = re.findall(r'<tr data-run="(\w+)"><td>.*?<span class="status (\w+)">', html)
    assert rows == [(ids[s], s) for s in ("cancelled", "failed", "succeeded", "running", "queued")]  # newest first
    assert f'href="/ui/runs/{ids["running"]}"' in html and f'href="/ui/policies/{ids["policy"]}"' in html
    assert 'aria-valuenow="3000"' in html and "3000 / 6000 (50%)" in html
    assert "<img" not in html and "&lt;img src=x onerror=&quot;window.pwned=1&quot;&gt;" in html  # escaped
    only = client.get("/ui/runs", params={"status": "failed"}).text
    assert re.findall(r'<tr data-run="(\w+)"', only) == [ids["failed"]]
    assert "No run is queued" not in only
    client.app.state.registry.runs.finish(ids["queued"], None, "gone")
    assert "No run is queued." in client.get("/ui/runs", params={"status": "queued"}).text
    bad = client.get("/ui/runs", params={"status": "bogus"})
    assert bad.status_code == 400 and "is not a run status" in bad.text


def test_a_runs_page_has_its_theta_and_policy_and_the_policy_page_links_back(client):
    ids = seed_runs(client.app.state.registry)
    done = client.get(f"/ui/runs/{ids['succeeded']}").text
    assert f'<a href="/ui/policies/{ids["policy"]}">policy {ids["policy"]}</a>' in done
    assert done.count('class="theta-line"') == 3 and "setTimeout" not in done
    running = client.get(f"/ui/runs/{ids['running']}").text
    assert 'data-status="running"' in running and "setTimeout(poll" in running  # only a live run polls
    assert f'href="/ui/runs/{ids["succeeded"]}"' in client.get(f"/ui/policies/{ids['policy']}").text
    # a policy trained elsewhere names a run this gateway never had: no link to a page that does not exist
    other = upload(client, train_policy(iterations=50, run_id="laptop-run"))
    assert 'href="/ui/runs/' not in client.get(f"/ui/policies/{other}").text
    svg = client.get(f"/ui/runs/{ids['running']}/theta.svg")
    assert svg.headers["content-type"].startswith("image/svg+xml") and svg.text.count('class="theta-line"') == 3
    assert svg.text.startswith('<svg xmlns="http://www.w3.org/2000/svg"')
    missing = client.get("/ui/runs/no-such-run")
    assert missing.status_code == 404 and "Run no-such-run is not stored here" in missing.text


def test_a_run_page_follows_the_run_live_in_a_real_browser(tmp_path):
    """The page polls: progress and theta grow without a reload while the run trains (written here into the
    gateway's own file, as its dispatcher would), and when the run ends the page shows how, with its policy."""
    db = tmp_path / "registry.db"
    registry = open_registry(db)
    ids = seed_runs(registry)
    live = registry.runs.create(PLANAR_RUN)
    registry.runs.report_progress(live.id, 300, 6000, theta_at(300))
    port = free_port()
    with gateway_process(db, port), sync_playwright() as pw:
        base = f"http://127.0.0.1:{port}"
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.goto(base + "/ui/runs")
        assert page.evaluate("document.documentElement.scrollWidth") <= 1200
        expect(page.locator("table.runs tbody tr")).to_have_count(6)
        page.screenshot(path=str(screenshot_path(tmp_path, "runs_list")), full_page=True)
        page.click(f'tr[data-run="{live.id}"] a')
        page.wait_for_url(f"**/ui/runs/{live.id}")
        page.evaluate("window.sameDocument = true")  # gone if the page reloads
        assert page.locator("#run-theta polyline").count() == 3
        first = len(page.locator("#run-theta polyline").first.get_attribute("points").split())
        for iteration in range(600, 3001, 300):
            registry.runs.report_progress(live.id, iteration, 6000, theta_at(iteration))
        expect(page.locator("#live-run .progress-text")).to_have_text("3000 / 6000 (50%)", timeout=10_000)
        page.wait_for_function("document.querySelector('#run-theta polyline').getAttribute('points')"
                               f".trim().split(' ').length > {first}", timeout=10_000)
        assert page.evaluate("window.sameDocument") is True
        assert page.locator("#run-theta polyline").count() == 3  # the new plot replaced the old one
        page.screenshot(path=str(screenshot_path(tmp_path, "run_live")), full_page=True)
        policy = train_policy(iterations=300, run_id=live.id)
        meta, _ = registry.policies.add(policy)
        registry.runs.finish(live.id, meta.id, None)
        expect(page.locator("#live-run .status")).to_have_text("succeeded", timeout=10_000)
        expect(page.locator(f'.outcome a[href="/ui/policies/{meta.id}"]')).to_be_visible()
        assert page.evaluate("window.sameDocument") is None  # reloaded once, to show the outcome
        page.click(f'.outcome a[href="/ui/policies/{meta.id}"]')
        page.wait_for_url(f"**/ui/policies/{meta.id}")
        page.click(f'.facts a[href="/ui/runs/{live.id}"]')  # and back to the run
        page.wait_for_url(f"**/ui/runs/{live.id}")
        page.goto(base + f"/ui/runs/{ids['failed']}")
        assert page.evaluate("window.pwned") is None  # the learner's error is text, not markup
        assert "onerror" in page.locator("p.error-line").inner_text()
        page.screenshot(path=str(screenshot_path(tmp_path, "run_failed")), full_page=True)
        browser.close()
    registry.close()
