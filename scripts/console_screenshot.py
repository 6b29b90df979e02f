"""Screenshot of the curator console for docs/console.md, from a real service and real scorecards.

Starts a memory service on a free loopback port, fills a buffer with the scorecards of a memory
agent's episodes (as `scorecard demo` does), relabels one entry as a curator would, opens the
console in Debian's headless chromium, signs in with a curator key, opens the most crowded entry
and saves a PNG.

    .venv/bin/python scripts/console_screenshot.py --out docs/console.png
"""

from __future__ import annotations

import argparse
import secrets
import tempfile
import time
from pathlib import Path

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait

from scorecard.cli.demo import fill_from_episodes
from scorecard.cli.models import DEFAULT_MEMORY_AGENT
from scorecard.client import MemoryClient
from scorecard.client.local import local_service

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
BUFFER = "fleet-online"


def browser(width: int, height: int, profile: str) -> webdriver.Chrome:
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--hide-scrollbars",
        f"--window-size={width},{height}",
        f"--user-data-dir={profile}",
    ):
        options.add_argument(flag)
    # An explicit driver path: Selenium Manager is never asked to fetch anything.
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)


def crowded_entry(mem: MemoryClient) -> int:
    """The entry whose scene has the most people (ties: a human collision first)."""
    best, best_score = None, (-1, -1)
    for entry in mem.iter_entries(BUFFER):
        scene = (entry.meta or {}).get("scene") or {}
        score = (len(scene.get("people", [])), int(scene.get("outcome", {}).get("event") == "human_collision"))
        if score > best_score:
            best, best_score = entry.id, score
    assert best is not None, "no entries were stored"
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs/console.png"))
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--checkpoint", type=Path, default=DEFAULT_MEMORY_AGENT)
    parser.add_argument("--size", default="1600x1000", help="browser window, WIDTHxHEIGHT")
    parser.add_argument("--keep", action="store_true", help="keep the service up afterwards (Ctrl-C ends)")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    admin, curator = secrets.token_urlsafe(12), secrets.token_urlsafe(12)
    keys = f"admin:ops:{admin},curator:curator-1:{curator}"
    with (
        tempfile.TemporaryDirectory(prefix="scorecard-shot-") as tmp,
        local_service(Path(tmp) / "data", api_keys=keys) as url,
    ):
        with MemoryClient(url, api_key=admin) as mem:
            fill_from_episodes(mem, BUFFER, args.checkpoint, args.episodes)
            target = crowded_entry(mem)
        with MemoryClient(url, api_key=curator) as mem:
            mem.relabel(BUFFER, target, -0.5, reason="crowded: the robot pushed through people here")
        driver = browser(width, height, str(Path(tmp) / "profile"))
        try:
            wait = WebDriverWait(driver, 20)
            # The page's own size, whatever the headless window's frame takes.
            driver.execute_cdp_cmd(
                "Emulation.setDeviceMetricsOverride",
                {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
            )
            driver.get(f"{url}/ui/")
            wait.until(lambda d: d.find_element(By.ID, "key").is_displayed())
            driver.find_element(By.ID, "key").send_keys(curator)
            driver.find_element(By.CSS_SELECTOR, "#login-form button").click()
            wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "#entries tbody tr[data-id]"))
            driver.find_element(By.ID, "goto-id").send_keys(str(target))
            driver.find_element(By.CSS_SELECTOR, "#goto button").click()
            wait.until(lambda d: d.find_element(By.CSS_SELECTOR, "#detail h2").text.startswith(f"Entry #{target}"))
            wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "#neighbours table"))
            time.sleep(0.3)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            driver.save_screenshot(str(args.out))
            print(f"saved {args.out} (entry #{target} of buffer {BUFFER!r}, {url})")
            if args.keep:
                print(f"console: {url}/ui/  curator key: {curator}  (Ctrl-C ends)")
                while True:
                    time.sleep(3600)
        finally:
            driver.quit()


if __name__ == "__main__":
    main()
