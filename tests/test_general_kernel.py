"""The compiled learning step of a general serial chain (somik._kernels.train_general) against
its plain-numpy reference, on a hand-made offset arm and a published 7-joint arm."""

from __future__ import annotations

import numpy as np
import pytest

from somik import _kernels
from somik.arms import published_urdf, robots_data_root
from somik.config import LearningConfig, Phase
from somik.path import PtpPath
from somik.robot import load_chain
from somik.som import SomEngine

OFFSET_ARM = """<?xml version="1.0"?>
<robot name="offset">
  <link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="tool"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.1" rpy="0.1 0 0"/><axis xyz="0 0 1"/><limit lower="-2.5" upper="2.5"/>
  </joint>
  <joint name="pitch" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0.05 0.04 0.2"/><axis xyz="0 1 0"/><limit lower="-2" upper="2"/></joint>
  <joint name="roll" type="continuous"><parent link="b"/><child link="c"/>
    <origin xyz="0 0 0.3" rpy="0 0.3 0.2"/><axis xyz="0.6 0 0.8"/></joint>
  <joint name="tip" type="fixed"><parent link="c"/><child link="tool"/>
    <origin xyz="0.05 0 0.25"/></joint>
</robot>
"""


def grid_of(rows: int, cols: int) -> np.ndarray:
    i, j = np.divmod(np.arange(rows * cols), cols)
    return np.stack([i, j], axis=1).astype(float)


@pytest.fixture(scope="module")
def offset(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "offset.urdf"
    path.write_text(OFFSET_ARM)
    return load_chain(path, "tool")


@pytest.fixture(scope="module")
def panda():
    if robots_data_root() is None:
        pytest.skip("example-robot-data is not installed (pip install 'somik[robots]')")
    return load_chain(*published_urdf("panda"))


def _run_both(chain, rows, cols, T, euclidean, gaussian, seed=0):
    rng = np.random.default_rng(seed)
    n = chain.n_joints
    lower = np.maximum(chain.lower, -np.pi)
    upper = np.minimum(chain.upper, np.pi)
    q0 = rng.uniform(lower, upper, (rows * cols, n))
    p0 = chain.tool_position(np.zeros(n))
    target = p0 + rng.uniform(-0.2, 0.2, (T, 3))
    # a schedule that keeps the neurons apart (rounding cannot flip a BMU)
    radius = np.where(np.arange(T) < T // 2, 2.0, np.where(np.arange(T) < 3 * T // 4, 1.0, 0.0))
    alpha = np.where(np.arange(T) < T // 2, 0.3, 0.1)
    args = (grid_of(rows, cols), np.asarray(chain.T_parent_joint), np.asarray(chain.axes),
            np.asarray(chain.T_last_tool), np.asarray(chain.lower, dtype=float),
            np.asarray(chain.upper, dtype=float), target, radius, alpha, euclidean, gaussian,
            0.05)
    q = q0.copy()
    tool = chain.tool_position(q).copy()
    bmu = _kernels.train_general(q, tool, *args)
    reference = _kernels.train_general_reference(
        q0, grid_of(rows, cols), chain, np.asarray(chain.lower, dtype=float),
        np.asarray(chain.upper, dtype=float), target, radius, alpha, euclidean, gaussian, 0.05,
    )
    return q0, q, tool, bmu, reference, target


@pytest.mark.parametrize(
    ("euclidean", "gaussian"), [(False, False), (True, False), (False, True), (True, True)]
)
def test_compiled_general_step_equals_the_numpy_reference(offset, euclidean, gaussian):
    q0, q, tool, _, reference, _ = _run_both(offset, 6, 6, 300, euclidean, gaussian)
    assert np.max(np.abs(q - q0)) > 0.1  # it learned something
    np.testing.assert_allclose(q, reference, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tool, offset.tool_position(q), rtol=0, atol=1e-13)
    assert np.all(q >= offset.lower) and np.all(q <= offset.upper)


def test_compiled_general_step_on_a_seven_joint_arm(panda):
    q0, q, tool, bmu, reference, target = _run_both(panda, 10, 10, 200, False, False)
    assert np.max(np.abs(q - q0)) > 0.1
    np.testing.assert_allclose(q, reference, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tool, panda.tool_position(q), rtol=0, atol=1e-13)
    # the last BMU: the neuron nearest the last target before the last step
    before = _run_both(panda, 10, 10, 199, False, False)[2]
    assert bmu == int(np.argmin(np.sum((before - target[-1]) ** 2, axis=1)))


def test_tool_points_is_the_chains_forward_kinematics(panda):
    q = np.random.default_rng(3).uniform(-2.0, 2.0, (50, panda.n_joints))
    np.testing.assert_allclose(
        _kernels.tool_points(q, np.asarray(panda.T_parent_joint), np.asarray(panda.axes),
                             np.asarray(panda.T_last_tool)),
        panda.tool_position(q), rtol=0, atol=1e-14,
    )


def test_the_engine_learns_a_seven_joint_arm_with_the_compiled_step(panda):
    p0 = panda.tool_position(np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]))
    path = PtpPath(p0, p0 + np.array([0.0, 0.3, -0.4]), 0.0, 0.0)
    cfg = LearningConfig(rows=6, cols=6, iterations=2000,
                         schedule=(Phase(500, 3, 0.3), Phase(1500, 1, 0.2), Phase(2000, 0, 0.1)))
    snap = SomEngine(panda, path, cfg).run()
    assert snap.quantisation_error < 0.1 * snap.history[0, 1]
    q = snap.q.reshape(-1, 7)
    np.testing.assert_allclose(panda.tool_position(q), snap.p_tip.reshape(-1, 3), atol=1e-12)
