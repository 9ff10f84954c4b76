"""The HTML report renders in a real browser with its figures shown (headless Debian Chromium).

Skips, saying why, when Chromium is not installed (`apt-get install chromium`; .ci/run installs it).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# The flags a closed network needs (no background connections), as root in a sandbox-less container.
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip

pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)")

IMAGES_SHOWN = """() => Array.from(document.images).map(i => [i.getAttribute('alt') || '', i.complete && i.naturalWidth > 0])"""


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    subprocess.run([sys.executable, str(ROOT / "tools" / "report.py"), "--no-execute", "--out", str(out)], check=True,
                   capture_output=True)  # fmt: skip
    return out


@pytest.fixture(scope="module")
def page():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield browser.new_page()
        browser.close()


def test_index_shows_every_figure(report, page):
    page.goto((report / "index.html").as_uri())
    images = page.evaluate(IMAGES_SHOWN)
    pngs = sorted(p.stem for p in (ROOT / "figures").glob("*.png"))
    assert sorted(alt for alt, _ in images) == pngs
    assert all(ok for _, ok in images), [alt for alt, ok in images if not ok]
    links = page.eval_on_selector_all("ol a", "els => els.map(e => e.getAttribute('href'))")
    assert links == [f"{p.stem}.html" for p in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))]


def test_a_notebook_page_shows_its_figures(report, page):
    page.goto((report / "04_quadratic_fit.html").as_uri())
    images = page.evaluate(IMAGES_SHOWN)
    assert len(images) >= 2 and all(ok for _, ok in images)
    assert "04 · The quadratic velocity fit" in page.title() or page.locator("h1").first.inner_text().startswith("04")
