"""Open a report page in headless Chromium and say what a person would see go wrong: console errors, images
that did not load, a page wider than its window. The checks read the page as rendered, which no HTML parse can.

Debian's ``chromium`` and ``chromium-driver`` (``make test`` installs them as root); the driver is always
given by path and ``SE_OFFLINE`` is set, so Selenium Manager never downloads anything.
"""

from __future__ import annotations

import base64
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from selenium.webdriver.remote.webdriver import WebDriver

INSTALL_HINT = "apt-get install chromium chromium-driver (or run `make test` as root)"
CHROMEDRIVER = "/usr/bin/chromedriver"
CHROMIUM = ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome")
MAX_SCREENSHOT_HEIGHT = 12_000
"""Pixels: a report is a few screens tall, so anything taller is a page gone wrong; cap the PNG."""

_IMAGES_JS = """
const done = arguments[arguments.length - 1];
const images = [...document.images];
for (const img of images) if (img.loading === 'lazy') img.loading = 'eager';  // what is below the fold loads too
const deadline = Date.now() + 5000;
(function wait() {
  if (images.every(img => img.complete) || Date.now() > deadline) {
    done(images.filter(img => !img.complete || img.naturalWidth === 0)
               .map(img => img.getAttribute('src') || img.currentSrc || '(no src)').map(s => s.slice(0, 120)));
  } else setTimeout(wait, 50);
})();
"""

_WIDTH_JS = """
const view = window.innerWidth;
const wide = [];
for (const el of document.body ? document.body.querySelectorAll('*') : []) {
  const box = el.getBoundingClientRect();
  if (box.width === 0 || box.right <= view + 1) continue;
  // the outermost element past the edge, and none that a scrolling or clipping box holds in
  let parent = el.parentElement, inside = false;
  while (parent && parent !== document.body) {
    if (parent.getBoundingClientRect().right > view + 1 || getComputedStyle(parent).overflowX !== 'visible') {
      inside = true;
      break;
    }
    parent = parent.parentElement;
  }
  if (inside) continue;
  const classes = typeof el.className === 'string' ? el.className.trim().split(/\\s+/).filter(Boolean) : [];
  const name = el.tagName.toLowerCase() + (el.id ? '#' + el.id : '') + classes.map(c => '.' + c).join('');
  wide.push(name + ' (right edge ' + Math.round(box.right) + ' px, width ' + Math.round(box.width) + ' px)');
}
return {scroll: document.documentElement.scrollWidth, inner: view, wide: wide.slice(0, 10)};
"""
_HEIGHT_JS = "return Math.max(document.documentElement.scrollHeight, document.body ? document.body.scrollHeight : 0);"


@dataclass
class PageCheck:
    """What one page looked like at one window width."""

    page: Path
    width: int
    console_errors: list[str] = field(default_factory=list)
    broken_images: list[str] = field(default_factory=list)
    scroll_width: int = 0
    inner_width: int = 0
    wide_elements: list[str] = field(default_factory=list)
    """The outermost elements reaching past the window's right edge (tag#id.class, edge, width)."""
    screenshot: Path | None = None

    @property
    def too_wide(self) -> bool:
        return self.scroll_width > self.inner_width

    def width_problem(self) -> str:
        return (f"{self.page.name} at {self.width} px is {self.scroll_width} px wide (window {self.inner_width} px): "
                + "; ".join(self.wide_elements or ["no single element found"]))

    def problems(self) -> list[str]:
        """One line per failure (empty: the page is fine), for an assertion message a person can act on."""
        out = [f"console error: {e}" for e in self.console_errors]
        out += [f"image did not load: {src}" for src in self.broken_images]
        if self.too_wide:
            out.append(self.width_problem())
        return out


def chromium_paths() -> tuple[str, str] | None:
    """(browser, driver) of an installed Chromium, or None."""
    driver = CHROMEDRIVER if Path(CHROMEDRIVER).is_file() else shutil.which("chromedriver")
    browser = next((p for p in (shutil.which(name) for name in CHROMIUM) if p), None)
    return (browser, driver) if browser and driver else None


def missing_reason() -> str | None:
    """Why the browser checks cannot run here (None: they can)."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[test]')"
    if chromium_paths() is None:
        return f"no Chromium and chromedriver here: {INSTALL_HINT}"
    return None


def start_browser(width: int = 1400, height: int = 900) -> WebDriver:
    """A headless Chromium WebDriver that keeps every console message; never fetches a driver."""
    os.environ["SE_OFFLINE"] = "true"  # belt and braces: Selenium Manager is not called with a driver path
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    paths = chromium_paths()
    if paths is None:
        raise RuntimeError(f"no Chromium and chromedriver: {INSTALL_HINT}")
    browser, driver = paths
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--hide-scrollbars", f"--window-size={width},{height}"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    chrome = webdriver.Chrome(service=Service(executable_path=driver), options=options)
    chrome.set_page_load_timeout(60)
    chrome.set_script_timeout(30)
    return chrome


def console_errors(driver: WebDriver) -> list[str]:
    """The SEVERE console entries (script errors, failed requests) since the last call."""
    return [str(entry.get("message", entry)) for entry in driver.get_log("browser") if entry.get("level") == "SEVERE"]


def inspect(driver: WebDriver, page: Path, width: int) -> PageCheck:
    """The checks on the page as it is now (after a script or a click, too): images, console, width."""
    broken = driver.execute_async_script(_IMAGES_JS)
    layout = driver.execute_script(_WIDTH_JS)
    return PageCheck(Path(page), width, console_errors(driver), list(broken), int(layout["scroll"]),
                     int(layout["inner"]), list(layout["wide"]))


def check_page(driver: WebDriver, html_path: Path, width: int, screenshot_path: Path | None = None,
               height: int = 900) -> PageCheck:
    """Load ``html_path`` in a window ``width`` px wide; collect console errors, images that failed and the page's
    width, and save a screenshot of the whole page (so a person can look at what was checked)."""
    html_path = Path(html_path).resolve()
    # An exact CSS viewport, whatever the window decorations: innerWidth is then ``width``.
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                           {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
    driver.get_log("browser")  # drop what earlier pages logged
    driver.get(html_path.as_uri())
    check = inspect(driver, html_path, width)
    if screenshot_path is not None:
        screenshot_path = Path(screenshot_path)
        screenshot_path.parent.mkdir(parents=True, exist_ok=True)
        page_height = int(driver.execute_script(_HEIGHT_JS))
        clip = {"x": 0, "y": 0, "width": max(width, check.scroll_width),
                "height": min(max(height, page_height), MAX_SCREENSHOT_HEIGHT), "scale": 1}
        shot = driver.execute_cdp_cmd("Page.captureScreenshot",
                                      {"format": "png", "captureBeyondViewport": True, "clip": clip})
        screenshot_path.write_bytes(base64.b64decode(shot["data"]))
        check.screenshot = screenshot_path
    return check
