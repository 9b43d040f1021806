"""A somik study in ``optuna-dashboard`` (docs/deploy.md, "Watching a study"), in Chromium: each
objective of the study is named by its count, and the study's user attributes say what a somik
trial is, so the dashboard reads without somik. The screenshot is docs/deploy.md's picture
(``SOMIK_SCREENSHOT_DIR=assets`` makes ``assets/dashboard.png`` again).

Without /usr/bin/chromium or optuna-dashboard (``pip install 'somik[dashboard]'``) the test is
skipped with the reason; under ``CI=true`` it fails instead.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
from pathlib import Path

import optuna
import pytest
from pages import wait

from services import free_port, wait_for_port
from somik import tune
from somik.arms import ArmSetup
from somik.config import LearningConfig, SomikConfig

pytestmark = [pytest.mark.browser, pytest.mark.slow]

TINY = SomikConfig(learning=LearningConfig(rows=5, cols=5, iterations=2000))


def test_the_dashboard_shows_what_a_somik_trial_is(browser, shot_dir: Path, tmp_path: Path) -> None:
    dashboard = shutil.which("optuna-dashboard")
    if dashboard is None or importlib.util.find_spec("optuna_dashboard") is None:
        reason = "optuna-dashboard is not installed (pip install 'somik[dashboard]')"
        if os.environ.get("CI") == "true":
            pytest.fail(f"must run under CI=true: {reason}")
        pytest.skip(reason)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    url = f"sqlite:///{tmp_path}/study.db"
    settings = tune.TuneConfig(trials=8, seeds=1)
    study = tune.open_study(TINY, settings, tune.open_storage(url), "somik-waypoints")
    tune.search(study, TINY, settings, setup=ArmSetup.load(TINY))
    port = free_port()
    proc = subprocess.Popen([dashboard, url, "--port", str(port), "--host", "127.0.0.1",
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        assert wait_for_port(port, 60.0), proc.stderr
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(f"http://127.0.0.1:{port}/dashboard/studies/1")
        page.get_by_text("Study User Attributes").wait_for(timeout=60_000)
        body = page.locator("body")
        assert wait(lambda: "somik trial" in body.inner_text(), 30.0)
        text = body.inner_text()
        for words in ("learned seed by seed on up to 1 seed (0)", "somik scenario",
                      "lattice 5 x 5", "somik objective", "waypoints: waypoint neurons within"):
            assert words in text, words
        assert wait(lambda: page.get_by_text("Pareto Front", exact=True).count() > 0, 30.0)
        for count in tune.OBJECTIVES["waypoints"]:  # each objective named by its count
            label = tune.COUNTS[count].short
            assert wait(lambda label=label: page.get_by_text(label, exact=True).count() > 0,
                        30.0), label
        page.wait_for_timeout(1500)  # the plots' transitions
        shot = shot_dir / "dashboard.png"
        page.screenshot(path=str(shot), full_page=True)
        assert shot.stat().st_size > 20_000
        page.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
