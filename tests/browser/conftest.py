"""The browser of the browser tests: Debian's Chromium through Playwright, one per test module.

Without /usr/bin/chromium the tests are skipped with the reason; under ``CI=true`` they fail.
Screenshots go to ``SOMIK_SCREENSHOT_DIR`` when it is set (``SOMIK_SCREENSHOT_DIR=assets``
remakes the README's picture), else to pytest's temporary folder: a test run never writes
into the checkout.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
"""Chromium's flags for the tests: headless, software rendering, nothing fetched in the
background."""


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    if not CHROMIUM.exists():
        reason = f"{CHROMIUM} is missing (apt-get install chromium)"
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests must run under CI=true: {reason}")
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def shot_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where the module's screenshots go (see the module docstring)."""
    folder = os.environ.get("SOMIK_SCREENSHOT_DIR")
    path = Path(folder) if folder else tmp_path_factory.mktemp("shots")
    path.mkdir(parents=True, exist_ok=True)
    return path
