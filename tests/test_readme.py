"""The README's Python example runs and prints what it says, and its test command is the one CI
runs (.ci/run), so neither can go stale."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
TEST_COMMAND = "pip install -e '.[test]' && ruff check . && python -m pytest"


def blocks(language: str) -> list[str]:
    """The README's fenced code blocks in ``language``."""
    return re.findall(rf"^```{language}\n(.*?)^```$", README, flags=re.MULTILINE | re.DOTALL)


def test_the_python_example_learns_reads_out_and_tracks(capsys: pytest.CaptureFixture) -> None:
    (example,) = blocks("python")
    assert len(example.strip().splitlines()) <= 15
    exec(compile(example, "README.md", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    match = re.fullmatch(
        r"quantisation error (\S+) mm, tracking RMS joint error (\S+) deg\n", out
    )
    assert match is not None, out
    qe_mm, rms_deg = (float(v) for v in match.groups())
    assert 0.0 < qe_mm < 10.0  # the paper's lattice ends a few mm from its targets
    assert 0.0 < rms_deg < 5.0  # the refined readout is tracked within a few degrees


def test_the_quickstart_commands_and_ci_run_the_same_suite() -> None:
    (quickstart,) = blocks("bash")[:1]
    assert quickstart.splitlines() == ["pip install . && somik serve", TEST_COMMAND]
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert ci[-1] == TEST_COMMAND


def test_the_readme_is_short_and_its_links_exist() -> None:
    assert len(README.encode("utf-8")) <= 12_500
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        assert (ROOT / target).exists(), target
