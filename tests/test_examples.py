"""Every script in examples/ runs, with small arguments, and shows what it says it shows."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from pathlib import Path
from types import ModuleType

import pytest

from somik.config import SomikConfig
from somik.schedule import PRESETS

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(script: str, *args: str) -> str:
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def load(script: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(script.removesuffix(".py"), EXAMPLES / script)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_tested() -> None:
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == ["01_train_headless.py", "02_embed_viewer.py", "03_robustness_sweep.py"]
    for name in scripts:
        text = (EXAMPLES / name).read_text()
        assert text.startswith('"""') and "def main(" in text and "tyro.cli(main)" in text


def test_01_train_headless(tmp_path: Path) -> None:
    out = run("01_train_headless.py", "--iterations", "400", "--reports", "2",
              "--out", str(tmp_path))
    lines = out.splitlines()
    assert lines[0] == "learning 400 iterations, schedule 'paper', seed 0"
    assert lines[1].startswith("  iteration    200:") and lines[2].startswith("  iteration    400:")
    assert lines[3].startswith("readout 'refined': 100 samples")
    assert lines[4].startswith("PD tracking over 2 s")
    traj = (tmp_path / "traj.csv").read_text().splitlines()
    assert traj[0].startswith("s,waist,shoulder,elbow,wrist,x,y,z") and len(traj) == 101
    assert (tmp_path / "track.csv").read_text().startswith("t,waist_ref,waist,")


@pytest.mark.slow
def test_03_robustness_sweep_separates_the_schedules() -> None:
    out = run("03_robustness_sweep.py", "--schedules", "paper", "unsuitable", "--seeds", "2")
    lines = out.splitlines()
    assert lines[0] == "median [worst] over seeds 0..1"
    assert lines[1].split()[:3] == ["schedule", "QE", "(mm)"]
    rows = {line.split()[0]: line.split() for line in lines[3:]}
    assert set(rows) == {"paper", "unsuitable"}
    # the paper's schedule learns the path more closely than the unsuitable one on every seed
    # (its worst quantisation error is below the unsuitable's median), and the unsuitable one
    # never reaches it within 10 mm
    paper_worst = float(rows["paper"][2].strip("[]"))
    unsuitable_median = float(rows["unsuitable"][1])
    assert paper_worst < unsuitable_median
    assert rows["unsuitable"][-1] == "0/2"


@pytest.mark.slow
def test_02_embed_viewer_sets_up_and_exits() -> None:
    out = run("02_embed_viewer.py", "--port", "0", "--serve-seconds", "0")
    assert "course app at http://127.0.0.1:" in out


def test_02_embed_viewer_gives_each_tab_a_session_and_its_own_button() -> None:
    from somik.app.probe import Probe

    module = load("02_embed_viewer.py")
    app = module.CourseApp(SomikConfig(), port=0)
    probe = None
    try:
        probe = Probe(f"ws://127.0.0.1:{app.port}")
        deadline = time.monotonic() + 10
        while not app.sessions and time.monotonic() < deadline:
            time.sleep(0.01)
        (session,) = app.sessions.values()
        assert probe.wait_for(lambda: "/lab3/goal" in probe.node_updates)
        probe.click("Demo: unsuitable schedule")
        assert probe.wait_for(
            lambda: session.exp.config.learning.schedule == PRESETS["unsuitable"].phases
            and session.exp.config.learning.sampling == "cycle"
            and session.exp.engine is not None and session.exp.engine.iteration > 0
        )
        session.pause()  # no frames in flight while the tab closes
    finally:
        if probe is not None:
            probe.close()
        app.stop()
    assert not app.sessions


@pytest.mark.parametrize("script", ["01_train_headless.py", "03_robustness_sweep.py"])
def test_examples_explain_their_options(script: str) -> None:
    assert "--seed" in run(script, "--help")
