"""The console in a real browser: Debian's chromium, headless, driven by playwright, against
``sgdt serve`` on a loopback port, with the real LLM planner, compiler and closed loop.

An operator opens the page with the token, starts a held-out 8-item sandwich, sees frames
arrive and subgoals turn done, pauses mid-run, types guidance, sees the compiled edits in
words, confirms them, resumes, sees the replanned plan obey them and the success report; a
second tab watches the same episode; the page without the token is refused."""

from __future__ import annotations

import time

import httpx
import pytest

from tests.console.servers import CHROMIUM, CHROMIUM_ARGS

pytestmark = [pytest.mark.slow, pytest.mark.llm, pytest.mark.sim, pytest.mark.browser]

SEED = 10000  # held out (test split)


@pytest.fixture
def browser():
    playwright = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.fail(f"{CHROMIUM} is missing: scripts/setup installs Debian's chromium")
    with playwright.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


def item_picked_late(server) -> str:
    """The recipe's item (not a bread) that the plan picks last: still on the table when the
    guidance arrives."""
    state = httpx.get(server.base + "/api/state", headers=server.headers()).json()
    picks = [p["subgoal"].split()[2] for p in state["plan"] if p["subgoal"].startswith("PICK")]
    return [i for i in picks if i in state["recipe"][1:-1]][-1]


def test_an_operator_runs_guides_and_watches_an_episode(server, browser):
    refused = browser.new_page()
    for address in (server.base + "/", server.base + "/?token=wrong"):
        with pytest.raises(Exception, match="ERR_HTTP_RESPONSE_CODE_FAILURE"):
            refused.goto(address)  # an empty 403: the browser has nothing to show
        assert refused.request.get(address).status == 403
    refused.close()

    page, other = browser.new_page(), browser.new_page()
    errors: list[str] = []
    for tab in (page, other):
        tab.on("pageerror", lambda exc: errors.append(str(exc)))
        assert tab.goto(server.url).status == 200
        tab.wait_for_function("window.__sgdt.messages > 0")
    assert page.inner_text("[data-testid=state]") == "idle"

    page.select_option("[data-testid=items]", "8")
    page.fill("[data-testid=seed]", str(SEED))
    page.select_option("[data-testid=planner]", "llm")
    page.fill("[data-testid=pace]", "10")  # real time: a control step is 0.1 s
    page.click("[data-testid=start]")
    page.wait_for_function("window.__sgdt.frames > 5", timeout=120_000)
    page.wait_for_selector("[data-testid=plan] li[data-status=done]", timeout=60_000)
    assert "arms: chad · dave" in page.inner_text("[data-testid=arms]")
    assert "draft 1" in page.inner_text("[data-testid=timeline]")

    # the operator pauses to think (the arms hold still), types, confirms, resumes: however
    # loaded the machine, the words come before the item is placed
    page.click("[data-testid=pause]")
    page.wait_for_function("document.querySelector('[data-testid=state]').innerText "
                           "=== 'paused'", timeout=30_000)
    step = page.evaluate("window.__sgdt.step")
    item = item_picked_late(server)
    page.fill("[data-testid=guidance-input]", f"Leave out the {item}.")
    page.click("[data-testid=guidance-send]")
    page.wait_for_selector("[data-testid=compiled][data-state=compiled]", timeout=60_000)
    assert f"the {item} is left out" in page.inner_text("[data-testid=compiled]")
    page.click("[data-testid=guidance-confirm]")
    page.wait_for_function("document.querySelector('[data-testid=timeline]').innerText"
                           ".includes('guidance confirmed')", timeout=30_000)
    assert page.evaluate("window.__sgdt.step") == step  # paused all along: no step taken
    page.click("[data-testid=resume]")
    applied = f"guidance \"Leave out the {item}.\": applied: OMIT {item}"
    page.wait_for_function("document.querySelector('[data-testid=timeline]').innerText"
                           ".includes('guidance \"Leave out')", timeout=60_000)
    timeline = page.inner_text("[data-testid=timeline]")
    assert applied in timeline, timeline
    page.wait_for_selector("[data-testid=report-line]", timeout=180_000)
    report = page.inner_text("[data-testid=report-line]")
    assert report.startswith("success: yes"), (report, page.inner_text("[data-testid=timeline]"))
    shown = page.eval_on_selector_all("[data-testid=plan] li",
                                      "items => items.map(i => [i.textContent, i.dataset.status])")
    plan = [text for text, _ in shown]
    assert plan and all(status == "done" for _, status in shown), shown
    # the replanned plan leaves it out (an arm that held it already put it back down)
    assert not [p for p in plan if p.startswith("PUT ") and p.split()[2] == item]
    assert page.inner_text("[data-testid=state]") == "finished"

    # the second tab saw the same episode, live
    assert other.evaluate("window.__sgdt.frames") > 20
    other.wait_for_selector("[data-testid=report-line]")
    assert other.inner_text("[data-testid=report-line]") == report
    assert applied in other.inner_text("[data-testid=timeline]")
    assert page.get_attribute("[data-testid=gif]", "href").startswith("/api/episode.gif?token=")
    assert not errors, errors
    time.sleep(0.1)
