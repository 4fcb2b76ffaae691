"""Check the built leaderboard page in a real headless browser (Chromium via chromedriver).

    python -m kite_leaderboard.browser leaderboard-site/index.html --screenshot docs/images/leaderboard.png

Loads the page, checks that every table has rows, clicks the ``mean %`` column head of
the first table and checks that the rows come back sorted by it (descending, then
ascending on a second click), reads the browser's console log and fails on any error,
and saves a screenshot. Needs ``selenium`` (the ``test`` extra) and Debian's
``chromium`` and ``chromium-driver`` (``apt install chromium chromium-driver``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path


def find_chromium() -> tuple[str, str] | None:
    """(browser, driver) executables, or ``None`` when either is missing."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    driver = shutil.which("chromedriver") or (
        "/usr/bin/chromedriver" if Path("/usr/bin/chromedriver").exists() else None)
    return (browser, driver) if browser and driver else None


@dataclass
class PageCheck:
    tables: int = 0
    rows: list[int] = field(default_factory=list)
    sorted_descending: bool = False
    sorted_ascending: bool = False
    console_errors: list[str] = field(default_factory=list)
    screenshot: str | None = None

    @property
    def ok(self) -> bool:
        return (self.tables > 0 and all(self.rows) and self.sorted_descending and self.sorted_ascending
                and not self.console_errors)


def check_page(index: Path, screenshot: Path | None = None, attempts: int = 2) -> PageCheck:
    """Open ``index`` in headless Chromium, click-sort its first table, read its console.

    A fresh Chromium can lose its first page to a renderer swap under load (chromedriver's
    "aborted by navigation: Not attached to an active page"); such a driver error is retried
    with a new browser up to ``attempts`` times, and the last one is raised. A page that
    loads but fails a check is never retried: that is the result.
    """
    from selenium.common.exceptions import WebDriverException

    for attempt in range(attempts):
        try:
            return _check_page_once(index, screenshot)
        except WebDriverException:
            if attempt == attempts - 1:
                raise
    raise ValueError("attempts must be >= 1")


def _check_page_once(index: Path, screenshot: Path | None) -> PageCheck:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    found = find_chromium()
    if found is None:
        raise RuntimeError("chromium and chromedriver are needed: apt install chromium chromium-driver")
    options = webdriver.ChromeOptions()
    options.binary_location = found[0]
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1600,1000"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(found[1]), options=options)
    result = PageCheck()
    try:
        driver.get(Path(index).resolve().as_uri())
        WebDriverWait(driver, 30).until(lambda d: d.execute_script("return document.readyState") == "complete")
        if screenshot is not None:  # as the page opens: ranked order
            Path(screenshot).parent.mkdir(parents=True, exist_ok=True)
            driver.save_screenshot(str(screenshot))
            result.screenshot = str(screenshot)
        tables = driver.find_elements(By.CSS_SELECTOR, "table.board")
        result.tables = len(tables)
        result.rows = [len(t.find_elements(By.CSS_SELECTOR, "tbody tr")) for t in tables]
        if tables:
            first = tables[0]
            heads = first.find_elements(By.CSS_SELECTOR, "thead th")
            column = next(i for i, h in enumerate(heads) if h.text.strip().startswith("mean"))

            def keys() -> list[float]:
                return [float(r.find_elements(By.TAG_NAME, "td")[column].get_attribute("data-key"))
                        for r in first.find_elements(By.CSS_SELECTOR, "tbody tr")]

            heads[column].click()
            values = keys()
            result.sorted_descending = values == sorted(values, reverse=True)
            heads[column].click()
            values = keys()
            result.sorted_ascending = values == sorted(values)
        result.console_errors = [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    finally:
        driver.quit()
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m kite_leaderboard.browser", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("index", help="the built index.html")
    parser.add_argument("--screenshot", help="save a PNG of the page here")
    args = parser.parse_args(argv)
    result = check_page(Path(args.index), Path(args.screenshot) if args.screenshot else None)
    print(f"tables {result.tables}, rows {result.rows}, sorts descending {result.sorted_descending} and "
          f"ascending {result.sorted_ascending}, console errors {result.console_errors or 'none'}"
          + (f", screenshot {result.screenshot}" if result.screenshot else ""))
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
