"""The console page in a real browser against the running system.

Headless Chromium (Debian's ``chromium`` package, which ``.ci/run`` installs) driven by
Playwright through its executable path: no browser download. The daemon flies the mock
vehicle in the park scene (sitl.system); the console joins its Zenoh network as a client.
Every wait is on the page's own state (the badge, the frame's sequence number, the
verdict), never on a sleep.
"""

from __future__ import annotations

import asyncio
import os
import shutil
from pathlib import Path
from typing import Any

import pytest

from cinepilot.config.loader import parse_config
from sitl.system import flying_system, sim_config_text
from tests.console_serving import serving_console

pytestmark = pytest.mark.timeout(240)

CHROMIUM = os.environ.get("CINEPILOT_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
playwright_api = pytest.importorskip("playwright.async_api", reason="pip install playwright")
if not Path(CHROMIUM).exists():
    pytest.skip(
        f"no Chromium at {CHROMIUM}: apt-get install chromium (.ci/run does)",
        allow_module_level=True,
    )

DISTANCE = "shots.sequences[0].targets.man.distance_m"


def test_page_shows_the_flight_and_sends_shots(tmp_path: Path) -> None:
    async def scenario() -> None:
        async with flying_system(tmp_path) as system:
            port = int(system.daemon.config.zenoh.listen[0].rsplit(":", 1)[1])
            config = parse_config(sim_config_text(14550, port))
            async with (
                serving_console(config) as (server, _),
                playwright_api.async_playwright() as p,
            ):
                browser = await p.chromium.launch(
                    executable_path=CHROMIUM, args=["--no-sandbox"], headless=True
                )
                try:
                    await drive(system, browser, server.url, tmp_path)
                finally:
                    await browser.close()

    asyncio.run(scenario())


async def drive(system: Any, browser: Any, url: str, tmp_path: Path) -> None:
    page = await browser.new_page(viewport={"width": 1500, "height": 1100})
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    await page.goto(url)

    # The engagement state and its reason appear.
    await page.wait_for_function("document.getElementById('state').dataset.state === 'engaged'")
    reason = await page.text_content("#reason") or ""
    assert reason and "waiting" not in reason  # the daemon's reason, e.g. "flying the shot"

    # The frame keeps updating and shows the walkers once the camera has turned to them.
    seq = int(await page.get_attribute("#frame", "data-seq") or 0)
    await page.wait_for_function(f"+document.getElementById('frame').dataset.seq >= {seq + 4}")
    await page.wait_for_function("+document.getElementById('frame').dataset.targets >= 1")
    assert "sharp" in (await page.text_content("#dof") or "")
    assert (await page.text_content("#timeline-text") or "").count(" s") >= 1

    # An invalid edit: the validator's message inline, the send refused, nothing changed.
    name_before = system.daemon.script.name
    accepted_before = system.daemon.counters["shots_accepted"]
    distance = page.locator(f'input[data-path="{DISTANCE}"]')
    await distance.fill("-1")
    inline = page.locator(f'.msg[data-for="{DISTANCE}"]')
    await inline.filter(has_text="greater than 0").wait_for()
    await page.click("#send")
    await page.wait_for_function(
        "document.getElementById('verdict').dataset.source === 'validator'"
    )
    assert await page.get_attribute("#verdict", "data-accepted") == "false"
    assert f"{DISTANCE} = -1" in (await page.text_content("#issues") or "")
    assert system.daemon.script.name == name_before
    assert system.daemon.counters["shots_accepted"] == accepted_before

    # A valid edit: a composition point dragged on the frame, a distance; the daemon takes it.
    await distance.fill("6")
    await page.fill("#seq-name", "browser shot")
    await page.locator('fieldset.target[data-target="man"] button', has_text="add point").click()
    row = page.locator('fieldset.target[data-target="man"] .point-row.active')
    await row.locator("select").select_option("knees")
    box = await page.locator("#frame").bounding_box()
    assert box is not None
    await page.mouse.move(box["x"] + 0.5 * box["width"], box["y"] + 0.5 * box["height"])
    await page.mouse.down()
    await page.mouse.move(box["x"] + 0.4 * box["width"], box["y"] + 0.75 * box["height"], steps=5)
    await page.mouse.up()
    assert abs(float(await row.locator(".px").input_value()) - 0.4) < 0.02
    assert abs(float(await row.locator(".py").input_value()) - 0.75) < 0.02
    await page.wait_for_function("document.getElementById('validation').dataset.valid === 'true'")
    await page.click("#send")
    await page.wait_for_function(
        "document.getElementById('verdict').dataset.accepted === 'true'", timeout=15000
    )
    assert system.daemon.script.name == "console: browser shot"
    shot = system.daemon.script.sequences[0].target("man")
    assert shot is not None and shot.distance_m == 6.0
    assert any(p.point_name == "knees" and abs(p.x - 0.4) < 0.02 for p in shot.points)
    # The page's timeline follows the new script.
    await page.wait_for_function(
        "document.getElementById('timeline-text').textContent.includes('browser shot')"
    )
    await page.screenshot(path=str(tmp_path / "console.png"), full_page=True)
    assert not errors, errors
