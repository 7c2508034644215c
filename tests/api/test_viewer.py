"""The live viewer in a real browser: Playwright driving Debian's Chromium during a live mission.

Starts the two simulators and ``delaygcs serve``, opens ``/``, starts a
mission with the page's own button, sees the map redraw (two screenshots
differ) and the status text move on, clicks stop and sees ``stopped``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from gcs.live.config import live_mission
from tests.api.conftest import Stack, running_stack, wait_until

CHROMIUM = Path(os.environ.get("DELAYGCS_CHROMIUM", "/usr/bin/chromium"))
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

playwright_api = pytest.importorskip("playwright.sync_api")
pytestmark = [
    pytest.mark.integration,
    pytest.mark.slow,
    pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Chromium at {CHROMIUM}"),
]


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with running_stack(tmp_path_factory.mktemp("viewer")) as st:
        yield st


def test_viewer_follows_a_live_mission_and_stops_it(stack: Stack) -> None:
    with playwright_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 800})
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(stack.url + "/")
            canvas = page.locator("#map")
            idle = canvas.screenshot()
            page.click("#start")
            page.wait_for_function(
                "document.getElementById('status').textContent === 'running'", timeout=40_000
            )
            page.wait_for_function(
                "Number(document.getElementById('step').textContent) >= 5", timeout=10_000
            )
            shot1 = canvas.screenshot()
            step1 = page.text_content("#step")
            page.wait_for_timeout(1000)
            shot2 = canvas.screenshot()
            step2 = page.text_content("#step")
            assert shot1 != idle and shot2 != shot1  # drones and sets move on the map
            assert step1 != step2
            # the page drew what the API predicted: sets were present in the snapshot
            n_sets = page.evaluate("state.snap.horizon.length")
            assert n_sets == live_mission().horizon_steps  # one per step of the live horizon
            page.click("#stop")
            page.wait_for_function(
                "document.getElementById('status').textContent === 'stopped'", timeout=20_000
            )
            assert not errors, errors
        finally:
            browser.close()
    with stack.client() as c:
        wait_until(lambda: c.get("/missions/m1").json()["status"] == "stopped", 5, "stopped")
