"""The web page: the policy list, and one policy's state graph (Fig. 2), theta plot and Table I."""

import base64
import os
import re
from pathlib import Path

import httpx
import numpy as np
import pytest
from tests.helpers.gateway import AUTH, free_port, gateway_process, train_policy
from playwright.sync_api import sync_playwright

from tendril.core.lattice import OFF_LATTICE
from tendril.files import load_scenario
from tendril.policy_file import Execution, Memory, PolicyFile

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "web_page.png"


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
    table_i = re.search(r'<table class="table-i">.*?<tbody>(.*?)</tbody>', html).group(1)
    assert table_i.count("<tr>") == 6 and table_i.count('<td class="p"') == 6 * 15  # Table I: actions x states


def test_a_large_lattice_gets_a_nested_grid(client, spatial):
    lattice = spatial.lattice()
    n = lattice.n_states
    s_obj = [0.5 if k % 40 == 7 else 0.0 for k in range(n)]
    policy = PolicyFile(theta=(0.5, 5.0, -10.0), w=(0.0, 0.0, 0.0), scenario=spatial, lattice=lattice.describe(),
                        memory=Memory(I_avg=[0.1] * n, S_obj=s_obj),
                        table={"actions": lattice.action_names, "states": lattice.state_names,
                               "percent": (np.full((lattice.n_actions, n), 100 / lattice.n_actions)).tolist()},
                        executions=[Execution(theta=(0.5, 5.0, -10.0), w=(0, 0, 0), start_state=0, final_state=7)],
                        theta_history=[], provenance=train_policy().provenance)
    html = client.get(f"/ui/policies/{upload(client, policy)}").text
    assert html.count('<g class="state ') == n == 135
    assert html.count('<g class="state goal"') == 4
    assert "kept no theta history" in html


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
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1100, "height": 900}, device_scale_factor=1)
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
        target = SCREENSHOT if os.environ.get("TENDRIL_UPDATE_SCREENSHOT") == "1" else tmp_path / "web_page.png"
        page.screenshot(path=str(target), full_page=True)
        browser.close()
    assert target.stat().st_size > 20_000
