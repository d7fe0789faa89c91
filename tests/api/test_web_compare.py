"""Comparing policies on one page, the list that leads there fitting 1200 px, and hostile names kept as text."""

import re

import httpx
import numpy as np
import pytest
from tests.api.test_web import launch, screenshot_path, spatial_policy, upload
from tests.helpers.gateway import AUTH, free_port, gateway_process, train_policy
from playwright.sync_api import sync_playwright

from tendril.files import load_scenario
from tendril.paper import paper_table

HOSTILE = '<img src=x onerror="window.pwned=1">'
HOSTILE_RUN = '"><script>window.pwned=2</script>'


@pytest.mark.parametrize("query, problem", [
    ("ids=1", "Comparing needs 2 to 6 different policy ids"),
    ("ids=1,1", "Comparing needs 2 to 6 different policy ids"),
    ("", "Comparing needs 2 to 6 different policy ids"),
    ("ids=1,2,3,4,5,6,7", "At most 6 policies can be compared at once."),
    ("ids=1,two", "&#x27;two&#x27; is not a policy id"),
    ("ids=1,0", "&#x27;0&#x27; is not a policy id"),
    (f"ids=1,{2**63}", "is not a policy id"),
])
def test_a_comparison_it_cannot_make_is_a_page_that_says_why(client, query, problem):
    reply = client.get(f"/ui/compare?{query}")
    assert reply.status_code == 400 and reply.headers["content-type"].startswith("text/html")
    assert problem in reply.text and 'href="/"' in reply.text


def test_comparing_a_policy_that_is_not_stored_is_a_404_page(client):
    first = upload(client, train_policy(iterations=50))
    reply = client.get(f"/ui/compare?ids={first},999")
    assert reply.status_code == 404 and "Policy 999 is not stored here" in reply.text


def planar_pair(client) -> tuple[list[int], list]:
    policies = [train_policy(seed=1, iterations=300, run_id="a"), train_policy(seed=2, iterations=600, run_id="b")]
    return [upload(client, p) for p in policies], policies


def test_two_planar_policies_side_by_side_with_the_paper(client):
    ids, policies = planar_pair(client)
    html = client.get("/ui/compare", params=[("ids", str(ids[0])), ("ids", str(ids[1]))]).text  # the list's form
    assert html == client.get(f"/ui/compare?ids={ids[0]},{ids[1]}").text  # and the short form: one page
    table = re.search(r'<table class="table-i compare">(.*?)</table>', html).group(1)
    groups = re.findall(r'<tbody class="action">(.*?)</tbody>', table)
    assert len(groups) == 6 and "stay (proximal)" in groups[1] and "stay (distal)" in groups[4]
    paper = np.asarray(paper_table()["percent"])
    for a, group in enumerate(groups):
        rows = re.findall(r'<td class="who">([\w ]+)</td>(.*?)</tr>', group)
        assert [who for who, _ in rows] == [f"policy {ids[0]}", f"policy {ids[1]}", "paper"]
        expected = [np.asarray(p.table.percent)[a] for p in policies] + [paper[a]]
        for (_, cells), values in zip(rows, expected):
            assert [float(v) for v in re.findall(r">([\d.]+)</td>", cells)] == pytest.approx(values, abs=0.051)
    # theta: a panel per component, a line per policy in each
    assert re.findall(r'data-component="(\d)" data-series="(\d)"', html) == [
        (str(k), str(j)) for k in range(3) for j in range(2)]
    distances = re.search(r'<table class="distances">(.*?)</table>', html).group(1)
    between = np.abs(np.asarray(policies[0].table.percent) - np.asarray(policies[1].table.percent)).mean()
    assert f"{between:.2f}" in distances and distances.count('<td class="p">0.00</td>') == 2


def test_policies_of_other_lattices_share_the_theta_figure_but_not_the_table(client):
    planar = upload(client, train_policy(iterations=100))
    spatial = upload(client, spatial_policy())
    html = client.get(f"/ui/compare?ids={spatial},{planar}").text
    assert "have different lattices" in html and '<table class="table-i' not in html
    assert html.count('class="theta-line"') == 6
    other = upload(client, spatial_policy({5: 1.0}))
    both = client.get(f"/ui/compare?ids={spatial},{other}").text  # 135 states: the most likely action in each
    rows = re.findall(r'<tr class="state-row( agree)?"><th>(S\d+)</th>', both)
    assert [name for _, name in rows] == [f"S{k}" for k in range(1, 136)]
    assert 0 < sum(1 for agree, _ in rows if agree) < 135


def hostile_policy():
    """Every free-text field a policy file carries, set to markup: the pages must show it as text."""
    planar = load_scenario("planar")
    robot = planar.robot.model_copy(update={
        "sections": [s.model_copy(update={"name": f"{s.name}{HOSTILE}"}) for s in planar.robot.sections],
        "action_labels": ["up", HOSTILE, "down", "left", HOSTILE, "right"]})
    policy = train_policy(iterations=100, run_id=HOSTILE_RUN)
    provenance = policy.provenance.model_copy(update={"link_profile": HOSTILE, "warm_start_from": HOSTILE})
    return policy.model_copy(update={"scenario": planar.model_copy(update={"robot": robot}), "provenance": provenance,
                                     "table": policy.table.model_copy(update={"actions": robot.action_labels})})


def test_the_list_fits_1200_px_and_leads_to_a_comparison_in_a_real_browser(tmp_path):
    port = free_port()
    with gateway_process(tmp_path / "registry.db", port), sync_playwright() as pw:
        base = f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=base, headers=AUTH) as api:
            def post(policy) -> int:
                return api.post("/policies", content=policy.model_dump_json(),
                                headers={"Content-Type": "application/json"}).json()["id"]

            robots = ("tendril-1", "a-robot-with-a-very-long-name-0123456789-abcdefghij", "another-long-robot-name-x")
            ids = [post(train_policy(seed=k, iterations=200 * (k + 1), robots=robots[: k + 1],
                                     run_id=f"run-{k}-" + "x" * 150)) for k in range(3)]
            api.post(f"/policies/{ids[1]}/tags", json={"tags": [f"a-fairly-long-tag-number-{k}" for k in range(10)]})
            api.put("/aliases/planar/production-candidate-with-a-long-alias-name", json={"policy_id": ids[1]})
            hostile = post(hostile_policy())
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.goto(base + "/")
        card = page.locator(".card").first
        assert page.evaluate("document.documentElement.scrollWidth") <= 1200
        assert card.evaluate("c => c.scrollWidth <= c.clientWidth")  # the table fits its card: no sideways scroll
        page.screenshot(path=str(screenshot_path(tmp_path, "policy_list")), full_page=True)
        for policy_id in ids[:2]:
            page.check(f'input[name=ids][value="{policy_id}"]')
        page.click("form.compare-form button[type=submit]")
        page.wait_for_url(re.compile(r"/ui/compare\?"))
        assert page.locator("h1").inner_text() == f"Comparing policies {ids[1]}, {ids[0]}"  # as listed: newest first
        assert page.locator("svg.theta-plot polyline").count() == 6
        assert page.locator("table.table-i.compare tbody.action").count() == 6
        assert page.evaluate("document.documentElement.scrollWidth") <= 1200
        page.screenshot(path=str(screenshot_path(tmp_path, "compare")), full_page=True)
        for path, shown in ((f"/ui/compare?ids={hostile},{ids[0]}", HOSTILE_RUN), (f"/ui/policies/{hostile}", HOSTILE)):
            page.goto(base + path)
            assert page.evaluate("window.pwned") is None, path
            assert shown in page.locator("main").inner_text(), path  # shown, as text
        labels = page.locator("table.table-i tbody th").all_inner_texts()
        assert labels[1] == f"{HOSTILE} (proximal{HOSTILE})" and labels[4] == f"{HOSTILE} (distal{HOSTILE})"
        assert HOSTILE_RUN in page.locator(".facts").inner_text()
        page.screenshot(path=str(screenshot_path(tmp_path, "hostile")), full_page=True)
        browser.close()
