"""Rewrite the kept studies' ``report.html`` (``bench/measured/*/``) from their ``metrics.json`` with today's
report code, and screenshot each page at 1,400 px in headless Chromium where it is installed, so the kept
records read as today's reports do. Prints one row per page.

Usage: python bench/rebuild_measured_reports.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from _common import report
from eval.studies.mgh import write_report as study_report
from eval.world_model_report import write_report as world_model_report

MEASURED = Path(__file__).resolve().parent / "measured"
STALE = ("rq1.png", "rq2.png", "study.png", "drift.png")
"""The PNG plots of the reports before their charts were inline SVG."""


def main() -> None:
    sys.path.insert(0, str(MEASURED.parents[1] / "tests"))  # the report-page checks (tests/browser.py)
    from browser import check_page, missing_reason, start_browser

    pages = []
    for folder in sorted(p.parent for p in MEASURED.glob("*/metrics.json")):
        metrics = json.loads((folder / "metrics.json").read_text())
        if "rows" in metrics:
            world_model_report(folder, "RQ3: world-model fidelity by training-set size", metrics, {})
        elif "rq1" in metrics or "rq2" in metrics:
            study_report(metrics, folder)
        else:
            continue
        for name in STALE:
            (folder / name).unlink(missing_ok=True)
        pages.append(folder / "report.html")
    driver = None if missing_reason() else start_browser()
    rows = []
    for page in pages:
        row = {"page": str(page.relative_to(MEASURED)), "screenshot": None, "problems": None}
        if driver is not None:
            check = check_page(driver, page, 1400, page.parent / "screenshot-1400.png")
            row.update(screenshot=str(check.screenshot.relative_to(MEASURED)), problems=len(check.problems()))
        rows.append(row)
    if driver is not None:
        driver.quit()
    report("rebuild_measured_reports", rows)


if __name__ == "__main__":
    main()
