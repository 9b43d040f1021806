"""``somik track``: traj.csv in, track.csv and metrics out; bad input is one line and status 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from somik.cli import run
from somik.config import PathConfig
from somik.path import PtpPath
from somik.robot import load_chain, planar_view


@pytest.fixture(scope="module")
def traj_csv(tmp_path_factory):
    """traj.csv of the paper's line solved in closed form (50 samples)."""
    chain = load_chain()
    planar = planar_view(chain)
    path = PtpPath.from_config(PathConfig())
    s = np.linspace(0.0, 1.0, 50)
    _, r, z = planar.to_plane(path.point(s))
    theta, _ = planar.ik(r, z, path.phi(s), elbow=-1)
    q = planar.to_q(np.zeros(len(s)), theta)
    lines = ["s,waist,shoulder,elbow,wrist,x,y,z,phi,reachable,residual_m"]
    for k in range(len(s)):
        p = chain.tool_position(q[k])
        values = [s[k], *q[k], *p, theta[k].sum()]
        lines.append(",".join(repr(float(v)) for v in values) + ",1,0.0")
    target = tmp_path_factory.mktemp("traj") / "traj.csv"
    target.write_text("\n".join(lines) + "\n")
    return target



def test_track_writes_csv_metrics_and_a_summary(traj_csv, tmp_path, capsys):
    out, metrics = tmp_path / "track.csv", tmp_path / "m.json"
    status = run(["track", "--trajectory", str(traj_csv), "--out", str(out),
                  "--metrics", str(metrics), "--duration", "1.5", "--kp", "1500",
                  "--kd", "10", "20", "10", "5", "--rate", "500"])
    assert status == 0
    text = capsys.readouterr().out
    assert "tracked 4 joints (pd) for 2 s at 500 Hz (1001 ticks)" in text
    assert "  RMS joint error: " in text and f"wrote {out}, {metrics}" in text
    header = out.read_text().splitlines()[0].split(",")
    assert header[:3] == ["t", "waist_ref", "waist"] and header[-3:] == ["x", "y", "z"]
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table.shape == (1001, 24)
    assert table[-1, 0] == pytest.approx(2.0)
    values = json.loads(metrics.read_text())
    assert values["rms_error_deg"] > 0 and 0 <= values["saturation_fraction"] <= 1


def test_the_controller_is_chosen_on_the_command_line(traj_csv, tmp_path, capsys):
    """--controller computed-torque runs the same motors and gains under the other law."""
    runs = {}
    for name in ("pd", "computed-torque"):
        metrics = tmp_path / f"{name}.json"
        assert run(["track", "--trajectory", str(traj_csv), "--out", str(tmp_path / "t.csv"),
                    "--metrics", str(metrics), "--controller", name]) == 0
        assert f"tracked 4 joints ({name}) for 2.5 s" in capsys.readouterr().out
        runs[name] = json.loads(metrics.read_text())
    assert runs["pd"]["rms_error_rad"] != runs["computed-torque"]["rms_error_rad"]
    assert runs["pd"]["final_tip_error_m"] > 10 * runs["computed-torque"]["final_tip_error_m"]


def test_config_file_then_options(traj_csv, tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text("[tracking]\nkp = [500.0]\nsettle_s = 0.0\n[motors]\nsupply_voltage = 12\n")
    m_file, m_cli = tmp_path / "file.json", tmp_path / "cli.json"
    common = ["track", "--trajectory", str(traj_csv), "--config", str(config)]
    assert run([*common, "--out", str(tmp_path / "a.csv"), "--metrics", str(m_file)]) == 0
    assert run([*common, "--out", str(tmp_path / "b.csv"), "--metrics", str(m_cli),
                "--kp", "3000"]) == 0
    from_file, from_cli = json.loads(m_file.read_text()), json.loads(m_cli.read_text())
    assert from_cli["rms_error_rad"] < from_file["rms_error_rad"]
    assert len((tmp_path / "a.csv").read_text().splitlines()) == 1 + 2001  # settle_s = 0
    capsys.readouterr()


def test_track_without_trajectory_learns_first(tmp_path, capsys):
    out = tmp_path / "track.csv"
    assert run(["track", "--readout", "waypoints", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "learned 20000 iterations on a 10x10 lattice, waypoints readout" in text
    assert out.is_file()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--kp", "1", "2"], "tracking.kp needs 1 value or 4 (one per joint), got 2"),
        (["--duration", "0"], "tracking.duration_s must be > 0 s"),
        (["--rate", "10"], "tracking.rate_hz must be in [50, 100000] Hz"),
        (["--readout", "lookup"], "it cannot be used with --trajectory"),
    ],
)
def test_bad_options_are_one_line_errors(traj_csv, tmp_path, capsys, args, message):
    status = run(["track", "--trajectory", str(traj_csv), "--out", str(tmp_path / "x.csv"),
                  *args])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("somik: error: ") and message in err
    assert err.count("\n") == 1
    assert not (tmp_path / "x.csv").exists()


def test_bad_trajectory_file_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("s,shoulder,elbow\n0,0,0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "somik", "track", "--trajectory", str(bad),
         "--out", str(tmp_path / "t.csv")],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"somik: error: {bad}: the header must start with s,waist,shoulder,elbow,wrist (s, then "
        "the chain's joints in order); got s,shoulder,elbow"
    ]
