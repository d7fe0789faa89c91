"""Editing a policy's tags and aliases from its page, with the write token, through the REST API."""

import re

import httpx
from tests.api.test_web import launch, screenshot_path
from tests.helpers.gateway import AUTH, TOKEN, free_port, gateway_process, train_policy
from playwright.sync_api import expect, sync_playwright


def test_the_page_edits_tags_and_aliases_with_the_token_in_a_real_browser(tmp_path):
    port = free_port()
    with gateway_process(tmp_path / "registry.db", port), sync_playwright() as pw:
        base = f"http://127.0.0.1:{port}"
        api = httpx.Client(base_url=base)
        policy_id = api.post("/policies", content=train_policy(iterations=100).model_dump_json(),
                             headers={**AUTH, "Content-Type": "application/json"}).json()["id"]
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        requests = []
        page.on("request", lambda request: requests.append(request))
        page.goto(f"{base}/ui/policies/{policy_id}")
        editor = page.locator("#edit-labels")
        problem = editor.locator(".edit-error")
        assert editor.locator("button[data-remove-alias]").count() == 0  # latest is the registry's: no button

        editor.locator("input[name=tags]").fill("paper, seed-0")
        editor.locator("form.add-tags button").click()
        expect(problem).to_have_text("Type the gateway's write token first.")  # nothing was sent without it
        editor.locator("input[name=token]").fill("not-the-token")
        editor.locator("form.add-tags button").click()
        expect(problem).to_contain_text("403")
        assert problem.evaluate("p => p.scrollHeight <= 1.6 * parseFloat(getComputedStyle(p).lineHeight)")  # one line
        assert page.evaluate("sessionStorage.getItem('tendril-write-token')") is None  # a refused token is forgotten
        editor.screenshot(path=str(screenshot_path(tmp_path, "edit_refused")))
        assert api.get(f"/policies/{policy_id}").json()["tags"] == []

        editor.locator("input[name=token]").fill(TOKEN)
        with page.expect_navigation():  # the page reloads to show what is stored
            editor.locator("form.add-tags button").click()
        assert api.get(f"/policies/{policy_id}").json()["tags"] == ["paper", "seed-0"]
        expect(editor.locator("button[data-remove-tag]")).to_have_count(2)
        assert editor.locator("input[name=token]").input_value() == TOKEN  # kept for this tab

        editor.locator("input[name=alias]").fill("production")
        with page.expect_navigation():
            editor.locator("form.set-alias button").click()
        aliases = api.get("/scenarios/planar/aliases").json()["aliases"]
        assert {"scenario": "planar", "alias": "production", "policy_id": policy_id} in aliases
        expect(page.locator(".badge.alias", has_text="production")).to_have_count(1)
        page.screenshot(path=str(screenshot_path(tmp_path, "edit_labels")), full_page=True)

        editor.locator("input[name=alias]").fill("9-not-an-alias")
        editor.locator("form.set-alias button").click()
        expect(problem).to_contain_text("422")
        editor.locator("input[name=alias]").fill("latest")
        editor.locator("form.set-alias button").click()
        expect(problem).to_contain_text("409")

        with page.expect_navigation():
            editor.locator('button[data-remove-tag="paper"]').click()
        assert api.get(f"/policies/{policy_id}").json()["tags"] == ["seed-0"]
        with page.expect_navigation():
            editor.locator('button[data-remove-alias="production"]').click()
        assert "production" not in api.get(f"/policies/{policy_id}").json()["aliases"]

        sent = [r for r in requests if r.method != "GET"]
        assert [(r.method, re.sub(r"\d+", "N", r.url.removeprefix(base))) for r in sent] == [
            ("POST", "/policies/N/tags"), ("POST", "/policies/N/tags"), ("PUT", "/aliases/planar/production"),
            ("PUT", "/aliases/planar/N-not-an-alias"), ("PUT", "/aliases/planar/latest"),
            ("DELETE", "/policies/N/tags/paper"), ("DELETE", "/aliases/planar/production")]
        assert all(r.headers.get("authorization", "").startswith("Bearer ") for r in sent)
        assert not any(TOKEN in r.url for r in requests)  # the token never travels in a URL
        browser.close()
        api.close()
