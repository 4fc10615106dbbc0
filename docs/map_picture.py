# SPDX-License-Identifier: GPL-3.0-or-later
"""The picture of `report --html` in README.md: the Unije template (the paper's scenario 2 at its size)
init -> run -> report --html, then the page in Debian's Chromium (Playwright), slider at a time of
the search (3.5 h after the loss, 30 min after the first take-off), screenshot into docs/figures/map.png.
Run: `make map-picture` (about 2 minutes)."""

import subprocess
import sys
import tempfile
from pathlib import Path

from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[1]
ES = [sys.executable, "-m", "ergosearch.cli"]
OUT = ROOT / "docs/figures/map.png"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        case = Path(tmp) / "unije"
        init = ["init", "unije", str(case), "--set", "mission.loss_time=2026-07-14T00:00:00Z"]  # clock times shown
        for cmd in (init, ["run", str(case)], ["report", str(case), "--html"]):
            subprocess.run([*ES, *cmd], check=True, stdout=subprocess.DEVNULL)
        page_file = case / "report/map.html"
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium",
                                  args=["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                                        "--disable-component-update", "--disable-sync", "--no-first-run"])
            page = b.new_page(viewport={"width": 1280, "height": 800})
            page.goto(page_file.as_uri())
            page.wait_for_function("window.ergosearch !== undefined")
            times = page.evaluate("window.ergosearch.frames")
            k = min(range(len(times)), key=lambda i: abs(times[i] - 12600.0))  # 30 min into the search
            page.evaluate(f"window.ergosearch.setFrame({k})")
            OUT.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(OUT))
            b.close()
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
