"""The HTML report opened in a real browser: headless Chromium through Selenium.

The report is built by its command line (``python -m pipeline.report``) from a small
synthetic ensemble; the test depends only on that command and its output folder. It fails on
any message the browser's console logs at level SEVERE (a missing file, a broken reference,
a script error) and on any ``<img>`` that did not decode (``naturalWidth == 0``), and saves a
screenshot of the page (``report_screenshot.png`` in the test's folder, and also to the path
in ``FAULTDEM_SCREENSHOT`` when that is set; ``docs/report_screenshot.png`` was made so).

Debian's ``chromium`` and ``chromium-driver`` are installed with apt-get when missing and the
test runs as root (as CI does); the browser runs with no network use at all (this machine's
network is closed): no sync, no component updates, no background requests, a fresh profile.
Marked ``browser``; ``.ci/run`` runs it explicitly.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_ensemble import write_realization

from .conftest import ROOT

pytestmark = pytest.mark.browser

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--window-size=1280,1600",
)


def _chromium() -> tuple[str, str]:
    """Paths of chromium and chromedriver, installing Debian's packages as root if missing."""
    names = ("chromium", "chromedriver")
    if not all(shutil.which(n) for n in names):
        if os.geteuid() != 0 or not shutil.which("apt-get"):
            pytest.skip("chromium/chromedriver missing and not root with apt-get to install them")
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        subprocess.run(["apt-get", "update", "-q"], check=True, env=env, capture_output=True, timeout=900)
        subprocess.run(
            ["apt-get", "install", "-y", "-q", "chromium", "chromium-driver"],
            check=True,
            env=env,
            capture_output=True,
            timeout=1800,
        )
    return shutil.which("chromium"), shutil.which("chromedriver")


@pytest.fixture(scope="module")
def report_index(tmp_path_factory, scene) -> Path:
    """report/index.html of a three-realization synthetic ensemble, built by the CLIs."""
    folder = tmp_path_factory.mktemp("browser")
    scene3 = scene.replace(**{"realizations.seeds": [5, 6, 7]})
    scene_path = folder / "scene.yaml"
    scene_path.write_text(scene3.to_yaml())
    files = [str(p) for k, dip in enumerate((57.0, 60.0, 62.0)) for p in write_realization(folder, scene3, k, dip)]
    ens = folder / "ensemble.nc"
    out = folder / "report"
    for args in (
        ["pipeline.ensemble", "--scene", str(scene_path), "--out", str(ens), *files],
        ["pipeline.report", "--scene", str(scene_path), "--input", str(ens), "--out", str(out), *files],
    ):
        subprocess.run([sys.executable, "-m", *args], check=True, cwd=ROOT, capture_output=True, timeout=600)
    return out / "index.html"


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    webdriver = pytest.importorskip("selenium.webdriver")
    binary, driver_path = _chromium()
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = webdriver.ChromeService(executable_path=driver_path)  # no Selenium Manager download
    driver = webdriver.Chrome(options=options, service=service)
    yield driver
    driver.quit()


def test_report_renders_in_chromium_without_errors(browser, report_index):
    browser.get(report_index.as_uri())  # returns once the page and its images have loaded
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]);"
    )
    assert len(images) >= 5, images  # the report's figures
    broken = [src for src, complete, width in images if not complete or width == 0]
    assert not broken, f"images that did not decode: {broken}"
    errors = [entry["message"] for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]
    assert not errors, f"console errors: {errors}"
    title = browser.title
    assert title and "demo" in browser.page_source
    shot = report_index.parent.parent / "report_screenshot.png"
    assert browser.save_screenshot(str(shot)) and shot.stat().st_size > 10_000
    if os.environ.get("FAULTDEM_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["FAULTDEM_SCREENSHOT"])


def test_a_missing_figure_is_caught(browser, report_index, tmp_path):
    """The check can fail: the same page with one figure removed has an image that does not
    decode and a console error."""
    copy = tmp_path / "report"
    shutil.copytree(report_index.parent, copy)
    victim = sorted(copy.glob("*.png"))[0]
    victim.unlink()
    browser.get_log("browser")  # drop earlier messages
    browser.get((copy / "index.html").as_uri())
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth]);"
    )
    assert [src for src, width in images if width == 0] == [victim.name]
    assert any(entry["level"] == "SEVERE" for entry in browser.get_log("browser"))
