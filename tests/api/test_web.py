"""The web page: the policy list, and one policy's state graph (Fig. 2), theta plot and Table I.

The browser helpers here (CHROMIUM, screenshot_path, spatial_policy) serve the other web tests too.
"""

import base64
import os
import re
from pathlib import Path

import httpx
import numpy as np
import pytest
from tests.helpers.gateway import AUTH, free_port, gateway_process, train_policy
from playwright.sync_api import sync_playwright

from tendril.core.features import FeatureMemory
from tendril.core.lattice import OFF_LATTICE
from tendril.files import load_scenario
from tendril.paper import paper_table
from tendril.policy_file import Execution, Memory, PolicyFile, build_policy_file

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "web_page.png"
SPATIAL_GOALS = {61: 0.3, 62: 1.0, 76: 0.5, 46: 0.2, 67: 0.1}  # 0-based state -> S_obj: S62, S63, ...


def screenshot_path(tmp_path: Path, name: str) -> Path:
    """Where a test's screenshot goes: TENDRIL_SCREENSHOT_DIR to look at them, else the test's own folder."""
    folder = Path(os.environ.get("TENDRIL_SCREENSHOT_DIR", tmp_path))
    folder.mkdir(parents=True, exist_ok=True)
    return folder / f"{name}.png"


def launch(pw):
    return pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


def spatial_policy(goals: dict[int, float] = SPATIAL_GOALS) -> PolicyFile:
    """A spatial (135-state) policy as a learner would write it: Table I from theta and a memory that saw
    every state, the goal from a few of them."""
    scenario = load_scenario("spatial")
    lattice = scenario.lattice()
    rng = np.random.default_rng(0)
    memory = FeatureMemory.empty(lattice)
    memory.seen[:] = True
    memory.i_avg[:] = rng.uniform(0.1, 0.6, lattice.n_states)
    for state, s_obj in goals.items():
        memory.s_obj[state] = s_obj
    history = np.cumsum(rng.normal(0, 0.05, (2001, 3)), axis=0)
    provenance = train_policy().provenance.model_copy(update={"iterations": 2000, "executions": 1})
    return build_policy_file(scenario, np.array([[0.5, 8.0, -6.0]]), np.zeros((1, 3)), [memory], [0], [62], history,
                             provenance)


def planar_moves() -> int:
    """Arrows the planar graph must have: every move to a neighbouring state."""
    lattice = load_scenario("planar").lattice()
    targets = lattice.neighbours
    return int(((targets != OFF_LATTICE) & (targets != np.arange(lattice.n_states)[:, None])).sum())


def upload(client, policy) -> int:
    reply = client.post("/policies", content=policy.model_dump_json(),
                        headers={**AUTH, "Content-Type": "application/json"})
    return reply.json()["id"]


def test_the_list_links_every_policy(client):
    first, second = upload(client, train_policy(seed=1)), upload(client, train_policy(seed=2))
    client.post(f"/policies/{first}/tags", json={"tags": ["paper"]}, headers=AUTH)
    page = client.get("/")
    assert page.headers["content-type"].startswith("text/html")
    assert re.findall(r'href="/ui/policies/(\d+)"', page.text) == [str(second), str(first)]
    assert '<span class="badge">paper</span>' in page.text and '<span class="badge alias">latest</span>' in page.text
    # a tick per policy, in a GET form to the comparison page
    assert re.findall(r'<input type="checkbox" name="ids" value="(\d+)"', page.text) == [str(second), str(first)]
    assert '<form method="get" action="/ui/compare"' in page.text


def test_the_empty_registry_says_so(client):
    assert "No policy is stored yet" in client.get("/").text


def test_an_empty_filter_says_what_it_filtered_and_a_missing_policy_is_a_page(client):
    upload(client, train_policy(seed=1))  # planar only
    empty = client.get("/", params={"scenario": "spatial"})
    assert empty.status_code == 200 and "No policy is stored yet" not in empty.text
    assert "No policy with scenario <code>spatial</code>" in empty.text and 'href="/"' in empty.text
    missing = client.get("/ui/policies/999")
    assert missing.status_code == 404 and missing.headers["content-type"].startswith("text/html")
    assert "Policy 999 is not stored here" in missing.text
    assert client.get("/policies/999").headers["content-type"].startswith("application/json")  # the API stays JSON


def test_the_policy_page_draws_the_planar_graph(client):
    policy = train_policy(iterations=1500, starts=tuple(range(15)))
    html = client.get(f"/ui/policies/{upload(client, policy)}").text
    states = re.findall(r'<g class="state (\w+)" data-state="(S\d+)"', html)
    assert [name for _, name in states] == [f"S{k}" for k in range(1, 16)]
    goal = {name for kind, name in states if kind == "goal"}
    assert goal == {f"S{k + 1}" for k, s in enumerate(policy.memory.S_obj) if s is not None and s > 0}
    assert goal == {"S5", "S9", "S12"}  # the paper's goal-viewing states
    shown = [float(p) for p in re.findall(r'<g class="move" data-p="([\d.]+)"', html)]
    assert len(shown) == planar_moves()
    assert sorted(shown)[-1] == pytest.approx(np.max(np.asarray(policy.table.percent)[[0, 2, 3, 5]]) / 100, abs=1e-4)
    assert html.count('class="theta-line"') == 3
    # Table I: per action, our row, the paper's and the difference, one cell per state
    table_i = re.search(r'<table class="table-i with-paper">(.*?)</table>', html).group(1)
    assert table_i.count('<tbody class="action">') == 6 and table_i.count('<td class="who">') == 6 * 3
    assert table_i.count('<td class="p"') == 2 * 6 * 15 and table_i.count('<td class="p d"') == 6 * 15


def graph_states(html: str) -> list[str]:
    return re.findall(r'<g class="state \w+" data-state="(S\d+)"', html)


def test_a_large_lattice_is_drawn_one_slice_at_a_time(client):
    """135 states in one graph are a tangle: the page shows the distal section's 15 configurations at one
    configuration of the proximal section, and links the 9 slices; together they cover every state once."""
    policy = spatial_policy()
    policy_id = upload(client, policy)
    first = client.get(f"/ui/policies/{policy_id}").text
    tabs = re.findall(r'<a class="slice-tab([\w -]*)" href="/ui/policies/\d+\?slice=(\d+)#graph"', first)
    assert [int(k) for _, k in tabs] == list(range(9))
    # the default slice is the one of the state that sees the goal best, S63 (0-based 62)
    assert graph_states(first) == [f"S{s + 1}" for s in (60, 63, 66, 69, 72, 61, 64, 67, 70, 73, 62, 65, 68, 71, 74)]
    assert [k for kind, k in tabs if "current" in kind] == ["4"]
    assert {int(k) for kind, k in tabs if "has-goal" in kind} == {s // 15 for s in SPATIAL_GOALS}
    assert "κ 0°, φ 120°" in first  # the proximal configuration this slice holds
    seen = []
    for k in range(9):
        html = client.get(f"/ui/policies/{policy_id}", params={"slice": k}).text
        states = graph_states(html)
        assert len(states) == 15 and all(15 * k < int(s[1:]) <= 15 * (k + 1) for s in states)
        goals = {int(s) for s in re.findall(r'<g class="state goal" data-state="S(\d+)"', html)}
        assert goals == {s + 1 for s in SPATIAL_GOALS if s // 15 == k}
        # Table I shows this slice's states, in order, 12 actions each
        table_i = re.search(r'<table class="table-i">(.*?)</table>', html).group(1)
        assert re.findall(r"<th class=state>(S\d+)</th>", table_i) == sorted(states, key=lambda s: int(s[1:]))
        assert table_i.count('<td class="p"') == 12 * 15
        seen += states
    assert sorted(seen, key=lambda s: int(s[1:])) == [f"S{k}" for k in range(1, 136)]
    assert client.get(f"/ui/policies/{policy_id}", params={"slice": 99}).text.count('<g class="state ') == 15
    # moves into other slices are no arrows, but their probability is said in the state
    assert re.search(r'<text class="elsewhere"[^>]*>slices \d+%</text>', first)


def test_table_i_of_the_planar_policy_stands_beside_the_papers(client):
    policy = train_policy(iterations=1500, starts=tuple(range(15)))
    html = client.get(f"/ui/policies/{upload(client, policy)}").text
    ours, paper = np.asarray(policy.table.percent), np.asarray(paper_table()["percent"])
    table_i = re.search(r'<table class="table-i with-paper">(.*?)</table>', html).group(1)
    groups = re.findall(r'<tbody class="action">(.*?)</tbody>', table_i)
    labels = [re.search(r'scope="rowgroup">([^<]+)</th>', g).group(1) for g in groups]
    assert labels == ["up", "stay (proximal)", "down", "left", "stay (distal)", "right"]
    for a, group in enumerate(groups):
        rows = re.findall(r'<td class="who">(\w+)</td>(.*?)</tr>', group)
        assert [who for who, _ in rows] == ["ours", "paper", "difference"]
        values = [[float(v.replace("−", "-")) for v in re.findall(r">([+−]?[\d.]+)</td>", cells)] for _, cells in rows]
        assert values[0] == pytest.approx(ours[a], abs=0.051) and values[1] == pytest.approx(paper[a], abs=0.051)
        assert values[2] == pytest.approx(ours[a] - paper[a], abs=0.11)
    mad = float(re.search(r'data-mad="([\d.]+)"', html).group(1))
    assert mad == pytest.approx(np.abs(ours - paper).mean(), abs=1e-4) and 0 < mad < 10
    assert "Mean absolute difference from the paper" in html and "the two rows are equal" in html


def test_only_the_papers_own_scenario_is_compared_with_the_paper(client):
    """planar-moved shares the lattice but not the goal: a difference from the paper would mean nothing."""
    moved = train_policy(iterations=50).model_copy(update={"scenario": load_scenario("planar-moved")})
    html = client.get(f"/ui/policies/{upload(client, moved)}").text
    assert '<table class="table-i">' in html and 'class="table-i with-paper"' not in html
    assert "from the paper" not in html
    assert "<th>stay (proximal)</th>" in html and "<th>stay (distal)</th>" in html  # still told apart


def rendered_thumbnails(scenario) -> dict[str, str]:
    """The tip camera's view of every state, as base64 PNGs, from the real scene."""
    from tendril.robot_sim.commands import encode_png
    from tendril.robot_sim.scene import TendrilScene
    from tendril.robot_sim.snapshot import state_images

    with TendrilScene(scenario) as scene:
        return {name: base64.b64encode(encode_png(image)).decode()
                for name, image in zip(scene.lattice.state_names, state_images(scene))}


def test_the_page_in_a_real_browser(tmp_path):
    """Chromium renders the page from `tendril api`; TENDRIL_UPDATE_SCREENSHOT=1 refreshes docs/web_page.png."""
    port = free_port()
    policy = train_policy(iterations=1500, starts=tuple(range(15)), run_id="table-i-seed-0")
    policy = policy.model_copy(update={"thumbnails": rendered_thumbnails(policy.scenario)})
    with gateway_process(tmp_path / "registry.db", port), sync_playwright() as pw:
        base = f"http://127.0.0.1:{port}"
        reply = httpx.post(f"{base}/policies", content=policy.model_dump_json(),
                           headers={**AUTH, "Content-Type": "application/json"})
        httpx.post(f"{base}/policies/{reply.json()['id']}/tags", json={"tags": ["paper-features"]}, headers=AUTH)
        httpx.put(f"{base}/aliases/planar/production", json={"policy_id": reply.json()["id"]}, headers=AUTH)
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 1200, "height": 900}, device_scale_factor=1)
        page.goto(base + "/")
        page.click("table.policies a")
        page.wait_for_url(re.compile(r"/ui/policies/\d+$"))
        assert page.locator("svg.state-graph g.state").count() == 15
        assert page.locator("svg.state-graph g.move").count() == planar_moves()
        assert page.locator("svg.state-graph g.state.goal").count() == 3
        assert page.locator("svg.theta-plot polyline").count() == 3
        assert page.locator(".views img").count() == 15 and page.locator(".views figure.goal").count() == 3
        box = page.locator("svg.state-graph").bounding_box()
        assert box["width"] > 600 and box["height"] > 300  # drawn, not collapsed
        assert page.locator("table.table-i.with-paper tr.paper").count() == 6
        assert page.locator("table.table-i th[scope=rowgroup]").all_inner_texts() == [
            "up", "stay (proximal)", "down", "left", "stay (distal)", "right"]
        assert "Mean absolute difference from the paper" in page.locator("p.mad").inner_text()
        assert page.locator("#edit-labels button[data-remove-alias=production]").count() == 1
        assert page.evaluate("document.documentElement.scrollWidth") <= 1200  # no sideways scrolling
        target = SCREENSHOT if os.environ.get("TENDRIL_UPDATE_SCREENSHOT") == "1" else screenshot_path(tmp_path,
                                                                                                        "web_page")
        page.screenshot(path=str(target), full_page=True)
        browser.close()
    assert target.stat().st_size > 20_000


def test_a_lattice_of_many_states_shows_a_bounded_table(client):
    """One section of 16 bending angles and 16 planes: 256 states, drawn whole (nothing to slice by), and a
    Table I of its first 200 states, saying so."""
    planar = load_scenario("planar")
    section = planar.robot.sections[0].model_copy(update={"bending_deg": list(range(-150, 170, 20)),
                                                           "phi_deg": list(range(0, 360, 22))[:16]})
    scenario = planar.model_copy(update={"name": "wide", "robot": planar.robot.model_copy(
        update={"sections": [section], "action_labels": None})})
    lattice = scenario.lattice()
    memory = FeatureMemory.empty(lattice)
    memory.seen[:] = True
    policy = build_policy_file(scenario, np.array([[0.5, 8.0, -6.0]]), np.zeros((1, 3)), [memory], [0], [0], None,
                               train_policy().provenance)
    html = client.get(f"/ui/policies/{upload(client, policy)}").text
    assert lattice.n_states == 256 and html.count('<g class="state ') == 256
    table_i = re.search(r'<table class="table-i">(.*?)</table>', html).group(1)
    assert table_i.count("<th class=state>") == 200 and table_i.count('<td class="p"') == 6 * 200
    assert "The first 200 of 256 states" in html


def test_the_spatial_lattice_slice_by_slice_in_a_real_browser(tmp_path):
    """The 135 states read one slice at a time: 15 states and their moves, tabs to the 8 others."""
    port = free_port()
    with gateway_process(tmp_path / "registry.db", port), sync_playwright() as pw:
        base = f"http://127.0.0.1:{port}"
        policy_id = httpx.post(f"{base}/policies", content=spatial_policy().model_dump_json(),
                               headers={**AUTH, "Content-Type": "application/json"}).json()["id"]
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.goto(f"{base}/ui/policies/{policy_id}")
        graph = page.locator("svg.state-graph")
        assert graph.locator("g.state").count() == 15 and page.locator(".slice-tab").count() == 9
        assert page.locator(".slice-tab.current").inner_text() == "κ 0°, φ 120°"
        assert graph.locator("g.state.goal").count() == 3  # S62, S63, S68 see the goal in this slice
        box = graph.bounding_box()
        assert box["width"] > 600 and box["height"] > 300
        assert page.evaluate("document.documentElement.scrollWidth") <= 1200
        page.screenshot(path=str(screenshot_path(tmp_path, "spatial_slice")), full_page=True)
        page.click("text=κ -90°, φ 240°")
        page.wait_for_url(re.compile(r"\?slice=2#graph$"))
        assert page.locator(".slice-tab.current").inner_text() == "κ -90°, φ 240°"
        names = graph.locator("g.state").evaluate_all("nodes => nodes.map(n => n.dataset.state)")
        assert sorted(int(n[1:]) for n in names) == list(range(31, 46))
        assert graph.locator("g.move").count() > 0 and graph.locator("g.state.goal").count() == 0
        page.goto(f"{base}/ui/policies/999")  # and a policy that is not there is a page a person reads
        assert "Policy 999 is not stored here" in page.locator("main").inner_text()
        browser.close()
