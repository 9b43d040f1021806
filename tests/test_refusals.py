"""Every refusal of a configured value names what fixes it: the configuration key a TOML file
sets (``tracking.substeps``) and, on the command line, its option (``--substeps``); and that
option, given, lets the run through."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from somik.cli import run
from somik.cli.flags import SECTIONS, flag_of, with_flags
from somik.config import ReadoutConfig, SomikConfig
from somik.errors import SomikError
from somik.robot import load_chain

BAD_VALUES = (float("nan"), -1, 0, 0.5, 10**9, -1e9, "no such", ("x",), (), (1.0, 2.0), True)
"""Values tried in every field; those a section refuses are what the test reads."""


def _refusals() -> list[tuple[str, str]]:
    """(key, message) of every value of BAD_VALUES a section refuses, over every field of
    every section the command line sets."""
    config = SomikConfig()
    out = []
    for name in SECTIONS:
        section = getattr(config, name)
        for f in dataclasses.fields(section):
            for bad in BAD_VALUES:
                try:
                    dataclasses.replace(section, **{f.name: bad})
                except SomikError as exc:
                    out.append((f"{name}.{f.name}", str(exc)))
                except (TypeError, ValueError, AttributeError):
                    pass  # a value of another type that the dataclass cannot hold at all
    return out


def test_every_refused_field_value_names_its_key_and_option():
    """A section refusing a value says which key, and the CLI's words add the option."""
    refusals = _refusals()
    assert len({key for key, _ in refusals}) >= 30  # most fields refuse something
    for key, message in refusals:
        named = [k for k in re.findall(r"\b[a-z]+\.[a-z_]+\b", message) if flag_of(k)]
        assert named, (key, message)  # names a key that has an option
        assert key in named or key.startswith("path.") or key.startswith("robot."), (
            key, message)
        shown = with_flags(message)
        assert all(flag_of(k) in shown for k in named), shown


def test_a_refusal_adds_each_option_once_and_keeps_the_message():
    message = ("(tracking.duration_s + tracking.settle_s) x tracking.rate_hz is 2000001 control "
               "ticks; at most 1000000 are simulated")
    shown = with_flags(message)
    assert shown.startswith(message)
    assert shown.endswith("(on the command line: --duration, --settle, --rate)")
    assert with_flags("--urdf and --robot both name the arm") == (
        "--urdf and --robot both name the arm")
    assert flag_of("tracking.substeps") == "--substeps" and flag_of("traj.csv") is None


@pytest.fixture(scope="module")
def traj_csv(tmp_path_factory):
    """A short trajectory of the bundled arm (traj.csv's columns)."""
    chain = load_chain()
    s = np.linspace(0.0, 1.0, 20)
    q = np.outer(1.0 - s, [0.0, 0.3, 0.6, 0.4]) + np.outer(s, [0.3, 0.5, 0.9, 0.6])
    lines = ["s," + ",".join(chain.joint_names)]
    lines += [",".join(repr(float(v)) for v in (s[k], *q[k])) for k in range(len(s))]
    target = tmp_path_factory.mktemp("refusals") / "traj.csv"
    target.write_text("\n".join(lines) + "\n")
    return target


@pytest.mark.parametrize(
    ("config", "args", "key", "fix"),
    [
        # the motors' fastest time constant needs a finer integrator step
        ("[motors]\nrotor_inertia = [1e-7]\n[tracking]\nkp = [200.0]\nkd = [2.0]\n", [],
         "tracking.substeps",
         lambda m: ["--substeps", m.split("use tracking.substeps >= ")[1].split()[0]]),
        # stiff gains on a slow control loop
        ("[tracking]\nkp = [20000.0]\nkd = [200.0]\n", ["--rate", "100", "--substeps", "20"],
         "tracking.rate_hz",
         lambda m: ["--rate", m.split("use tracking.rate_hz >= ")[1].split()[0]]),
        # more control ticks than are simulated
        ("", ["--duration", "150", "--rate", "10000"], "tracking.duration_s",
         lambda m: ["--duration", "1"]),
    ],
)
def test_a_refused_track_run_names_the_option_that_lets_it_through(
    traj_csv, tmp_path, capsys, config, args, key, fix
):
    toml = tmp_path / "c.toml"
    toml.write_text(config)
    base = ["track", "--trajectory", str(traj_csv), "--out", str(tmp_path / "t.csv"),
            "--config", str(toml), *args]
    assert run(base) == 2
    err = capsys.readouterr().err
    assert err.startswith("somik: error: ") and err.count("\n") == 1
    assert key in err and flag_of(key) in err, err
    assert run([*base, *fix(err)]) == 0, capsys.readouterr().err


def test_readout_fields_with_a_refusal_have_options():
    """Every field of the readout section is an option of learn and track (the sections the
    refusals above name are all built into the commands)."""
    for f in dataclasses.fields(ReadoutConfig):
        assert flag_of(f"readout.{f.name}") is not None
