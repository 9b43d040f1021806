"""Ctrl-C always ends a command with status 130, even when it comes while a library that
catches every exception in its imports (trimesh) is being imported."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from somik.errors import interrupts_deferred

CTRL_C_IN_TRIMESH_IMPORT = textwrap.dedent("""
    import importlib.abc, signal, sys

    class CtrlC(importlib.abc.MetaPathFinder):
        # Ctrl-C the moment trimesh imports a submodule inside its own try/except BaseException
        def find_spec(self, name, path, target=None):
            if name == "trimesh.path":
                sys.meta_path.remove(self)
                signal.raise_signal(signal.SIGINT)
            return None

    sys.meta_path.insert(0, CtrlC())
    from somik.cli import main
    main(sys.argv[1:])
""")


def test_ctrl_c_while_trimesh_imports_ends_the_command_with_130(tmp_path: Path) -> None:
    out = tmp_path / "traj.csv"
    run = subprocess.run(
        [sys.executable, "-c", CTRL_C_IN_TRIMESH_IMPORT, "learn", "--quiet", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert run.returncode == 130, run.stderr
    assert run.stderr.strip().splitlines()[-1] == "somik: interrupted"
    assert not out.exists()


def test_an_interrupt_inside_the_block_is_raised_when_it_ends() -> None:
    reached = []
    with pytest.raises(KeyboardInterrupt), interrupts_deferred():
        try:  # what trimesh does around its optional imports
            signal.raise_signal(signal.SIGINT)
        except BaseException:
            pytest.fail("the interrupt was raised inside the block")
        reached.append(True)
    assert reached
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_output_to_a_reader_that_went_is_not_an_error() -> None:
    """``somik learn --help | head``: the reader closes the pipe; nothing is said on stderr."""
    process = subprocess.Popen([sys.executable, "-m", "somik", "learn", "--help"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()  # the reader went before the help was written
    err = process.stderr.read().decode()
    assert process.wait(timeout=120) == 1
    assert err == "", err
