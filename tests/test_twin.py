"""The compiled kernels' Python twins (somik._twin): the same numbers to the bit as the compiled
kernels, and the start path of a server (a kernel not compiled yet while another thread holds
numba's compiler lock runs as its twin) learns the lattice the compiled kernels learn."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from somik import _kernels, _metrics_kernels, dynamics
from somik._twin import python_twin, runnable
from somik.config import LearningConfig, SomikConfig
from somik.path import PtpPath
from somik.som import SomEngine


def _planar_run(engine: SomEngine, iterations: int, euclidean: bool, gaussian: bool):
    """The arguments of one train_planar call over the engine's first ``iterations``."""
    model = engine.model
    s = engine.planned_samples()[:iterations]
    targets = engine.targets(s)
    n_t, alpha = engine.schedule.tables(iterations, start=0)
    theta = engine.initial_state()
    wrist = _kernels.wrist_positions(theta, model.arm.lengths, model.arm.L0)
    return (theta, wrist, engine.grid, np.asarray(model.arm.lengths, dtype=float),
            float(model.arm.L0), model.lower, model.upper, targets.match, targets.phi,
            np.asarray(engine.lattice_radius(n_t), dtype=float), alpha, euclidean, gaussian,
            float(engine.learning.damping), True, True)  # fmt: skip


@pytest.mark.parametrize(
    ("euclidean", "gaussian", "exact"), [(False, False, True), (True, True, True),
                                         (False, False, False)],
)  # fmt: skip
def test_the_planar_twin_learns_the_compiled_lattice_to_the_bit(
    chain, euclidean, gaussian, exact
) -> None:
    """400 iterations of Table 1 on the paper's arm (the widest neighbourhoods: every neuron
    moves), the closed-form and the damped least-squares step: equal arrays, not close."""
    path = PtpPath.from_config(SomikConfig().path)
    engine = SomEngine(chain, path, LearningConfig(seed=3))
    args = list(_planar_run(engine, 400, euclidean, gaussian))
    args[-1] = exact
    twin_args = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    bmu = _kernels.train_planar(*args)
    twin_bmu = python_twin(_kernels.train_planar)(*twin_args)
    assert twin_bmu == bmu
    assert not np.array_equal(args[0], engine.initial_state())  # it learned
    np.testing.assert_array_equal(twin_args[0], args[0])  # theta
    np.testing.assert_array_equal(twin_args[1], args[1])  # the wrist cache


def test_the_general_and_metrics_twins_equal_the_compiled_kernels(chain) -> None:
    rng = np.random.default_rng(5)
    n = chain.n_joints
    q0 = rng.uniform(np.maximum(chain.lower, -np.pi), np.minimum(chain.upper, np.pi), (36, n))
    i, j = np.divmod(np.arange(36), 6)
    grid = np.stack([i, j], axis=1).astype(float)
    target = chain.tool_position(np.zeros(n)) + rng.uniform(-0.2, 0.2, (150, 3))
    radius = np.linspace(3.0, 0.0, 150)
    alpha = np.linspace(0.5, 0.05, 150)
    out = []
    for kernel in (_kernels.train_general, python_twin(_kernels.train_general)):
        q = q0.copy()
        tool = chain.tool_position(q).copy()
        bmu = kernel(q, tool, grid, chain.T_parent_joint, chain.axes, chain.T_last_tool,
                     chain.lower, chain.upper, target, radius, alpha, True, True, 0.05)  # fmt: skip
        out.append((bmu, q, tool))
    assert out[0][0] == out[1][0]
    np.testing.assert_array_equal(out[1][1], out[0][1])
    np.testing.assert_array_equal(out[1][2], out[0][2])
    # the lattice metrics of that lattice on 400 samples, and the forward kinematics
    samples = chain.tool_position(q0[rng.integers(0, 36, 400)]) + rng.normal(0, 0.01, (400, 3))
    metrics = []
    kernel = _metrics_kernels.lattice_metrics_part
    for part in (kernel, python_twin(kernel)):
        wins, sums = np.zeros(36, dtype=np.int64), np.zeros(2)
        bmus, second, third = np.zeros(400, dtype=np.int64), np.zeros(400, dtype=np.int64), \
            np.zeros(400)  # fmt: skip
        part(out[0][2], out[0][2], samples, samples, grid, 0, 400, wins, sums, bmus, second,
             third)  # fmt: skip
        metrics.append((wins, sums, bmus, second, third))
    np.testing.assert_array_equal(metrics[1][0], metrics[0][0])
    np.testing.assert_array_equal(metrics[1][1], metrics[0][1])
    np.testing.assert_array_equal(chain.fk(q0, compiled=False), chain.fk(q0))


def test_the_dynamics_twin_equals_the_compiled_kernel(chain) -> None:
    model = dynamics.RigidBodyModel(chain)
    q = np.array([0.3, -0.4, 0.9, 0.2])[: chain.n_joints]
    qd = np.linspace(-1.0, 1.0, chain.n_joints)
    tau = np.linspace(0.5, -0.5, chain.n_joints)
    compiled = model.forward_dynamics(q, qd, tau)
    args = (*model.arrays(), model._zero, q, qd, tau)
    for kernel, out in ((dynamics.forward_dynamics, np.empty(chain.n_joints)),
                        (python_twin(dynamics.forward_dynamics), np.empty(chain.n_joints))):
        kernel(*args, out, *dynamics.new_workspace(chain.n_joints))  # fmt: skip
        np.testing.assert_array_equal(out, compiled)


def test_runnable_is_the_kernel_when_no_other_thread_compiles() -> None:
    assert runnable(_kernels.train_planar) is _kernels.train_planar


_START_PATH = """
import json, threading
import numpy as np
from numba.core.compiler_lock import global_compiler_lock
from somik import _kernels, _metrics_kernels
from somik.config import LearningConfig, SomikConfig
from somik.path import PtpPath
from somik.robot import load_chain
from somik.som import SomEngine

held, release = threading.Event(), threading.Event()
def compiling():  # stands in for the server's warm-up
    with global_compiler_lock:
        held.set()
        release.wait()
thread = threading.Thread(target=compiling)
thread.start()
held.wait()
chain = load_chain()
path = PtpPath.from_config(SomikConfig().path)
learning = LearningConfig(seed=1, iterations=1600)
engine = SomEngine(chain, path, learning)
engine.step(250)
engine.step(350)
interpreted = engine.snapshot()
twins_only = (not _kernels.train_planar.signatures
              and not _metrics_kernels.lattice_metrics_part.signatures)
release.set()
thread.join()
mixed = engine.run()  # the rest compiled, as somik learn goes on once its helper is done
reference = SomEngine(chain, path, learning)
reference.step(250)
reference.step(350)
compiled = reference.snapshot()
compiled_end = reference.run()
initial = SomEngine(chain, path, learning).snapshot()
def same(a, b):
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("q", "p_tip", "history"))
print(json.dumps({
    "twins_only": twins_only,
    "compiled_now": bool(_kernels.train_planar.signatures),
    "same_q": bool(np.array_equal(interpreted.q, compiled.q)),
    "same_tips": bool(np.array_equal(interpreted.p_tip, compiled.p_tip)),
    "same_history": bool(np.array_equal(interpreted.history, compiled.history)),
    "same_end": bool(same(mixed, compiled_end) and mixed.done),
    "learned": bool(not np.array_equal(interpreted.q, initial.q)),
}))
"""


@pytest.mark.slow
def test_the_start_path_learns_the_compiled_lattice() -> None:
    """In a fresh process, while another thread holds numba's compiler lock (as the server's
    warm-up does), an engine learns 600 iterations with the kernels' twins (nothing compiled
    meanwhile); the same run compiled afterwards gives the same lattice, tips and metrics
    history to the bit, and so does the first engine learning on to the end once the lock is
    released (compiled: the switch from the twin to the kernel between two slices, as in
    ``somik learn`` on a fresh install)."""
    out = subprocess.run(
        [sys.executable, "-c", _START_PATH], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result == {"twins_only": True, "compiled_now": True, "same_q": True,
                      "same_tips": True, "same_history": True, "same_end": True,
                      "learned": True}  # fmt: skip
