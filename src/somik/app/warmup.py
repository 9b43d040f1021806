"""Compile the numba kernels a session runs while the server starts, so no tab waits for them.

With an empty numba cache (a fresh install) the kernels take seconds to compile; warm, loading
them from the cache takes a fraction of that. :func:`warm_up` runs, on a background thread the
server starts once its URL is served, what a tab does in the order a student does it: open
(forward kinematics, the initial lattice and its metrics), Learn (the SOM kernel), the readout,
Track (the tracking simulation). Each kernel is called with the array types the session passes,
so a tab that opens afterwards compiles nothing (the tests check the numba dispatchers'
signatures). The page itself is never held back.

The thread holds numba's compiler lock from its first compile to its last, so a tab that opens
or learns meanwhile never waits for a compile: a kernel it calls that is not compiled yet runs
as its Python twin (:func:`somik._twin.runnable`, the same code interpreted, results equal to
the bit), and the first call after the kernel is compiled runs compiled. So a tab's first
learning frame on a fresh install comes as soon after Learn as on a warm one. The tracking
simulation has no twin: interpreted, a run would take longer than its compile, so
a Track pressed while the warm-up is still compiling waits for it (a trajectory to track needs
a learned lattice first, by which time the warm-up has usually finished).
"""

from __future__ import annotations

import dataclasses
import threading
from typing import TYPE_CHECKING

import numpy as np
from numba.core.compiler_lock import global_compiler_lock

from somik.readout import read_out
from somik.som import SomEngine
from somik.tracking import CONTROLLERS, simulate

if TYPE_CHECKING:
    from .shared import SharedArm


def warm_up(arm: SharedArm) -> None:
    """Run each kernel of a session once on the server's starting configuration (a few
    iterations, the readout, one tracking run of the result)."""
    setup = arm.setup
    config, chain, path = setup.config, setup.chain, setup.path
    chain.fk(np.zeros(chain.n_joints))
    engine = SomEngine(chain, path, config.learning, model=setup.model(path, config.learning))
    engine.step(min(10, engine.total))
    trajectory = read_out(engine.snapshot(), chain, path, config.readout)
    line = np.stack([path.p_world_start, path.p_world_end])
    for name in CONTROLLERS:  # each controller's kernels
        tracking = dataclasses.replace(config.tracking, controller=name)
        simulate(chain, trajectory, tracking, config.motors, p_world_line=line)
    # last (the largest to compile): a tab's small lattice is measured in numpy until then,
    # by the compiled kernels after
    engine.load_metrics_kernel()


class WarmUp:
    """:func:`warm_up` on a daemon thread, started at construction.

    Attributes:
        done: Set when the warm-up has finished (or failed: a session then meets the same
            problem itself and reports it in its tab).
        error: The exception the warm-up raised, or None.
    """

    def __init__(self, arm: SharedArm) -> None:
        self.done = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, args=(arm,), name="somik-warm-up", daemon=True
        )
        self._thread.start()

    def _run(self, arm: SharedArm) -> None:
        try:
            with global_compiler_lock:  # a session's uncompiled kernel runs as its twin meanwhile
                warm_up(arm)
        except Exception as exc:  # a session meets the same problem and reports it in its tab
            self.error = exc
        finally:
            self.done.set()
