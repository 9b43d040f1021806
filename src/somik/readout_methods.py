"""The readouts: how a trained lattice becomes joint angles along the path, one function each.

:data:`READOUTS` is the registry: name -> function, in the order the choices are listed
(``readout.method`` in the configuration, ``--readout`` on the command line, the GUI's Readout
menu and the figures all take their choices from it). Each readout is written once, against the
arm-model protocol (:class:`~somik.models.base.ArmModel`): it takes the model, the lattice in
the readouts' terms (:class:`~somik.models.base.Neurons`, the branch already chosen), the path,
the :class:`~somik.config.ReadoutConfig` and ``should_stop``, and returns a
:class:`ReadoutResult`; :func:`somik.readout.read_out` turns that into the
:class:`~somik.readout.Trajectory` with its metrics.

A new readout is one function here, decorated with ``@readout("name")``; its docstring's first
paragraph says what it does (docs/architecture.md), and its name is added to
:data:`somik.config.READOUT_METHODS` (``readout.method``'s choices; exported here too).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from somik.config import READOUT_METHODS as READOUT_METHODS  # the names, exported here too
from somik.continuity import continuous_units, continuous_waypoints, through_units
from somik.errors import stop_if_asked

if TYPE_CHECKING:
    from somik.config import ReadoutConfig
    from somik.models.base import ArmModel, Neurons, Targets
    from somik.path import PtpPath


@dataclass(frozen=True, eq=False)
class ReadoutResult:
    """What a readout returns: its samples, joint vectors and reachability.

    Attributes:
        targets: the K path samples the trajectory goes through (the model's view of them).
        q: (K, n) joint angles, rad, within the joint limits, continuous along the samples.
        reachable: (K,) bool, whether each sample's target can be reached (the model decides).
        counts: what the readout did, e.g. ``branch_replaced`` (neurons moved onto the
            trajectory's branch), ``waypoints_dropped``, ``refine_continued``.
    """

    targets: Targets
    q: np.ndarray
    reachable: np.ndarray
    counts: dict[str, float] = field(default_factory=dict)


class Readout(Protocol):
    """What a readout function is (see the module docstring)."""

    def __call__(
        self,
        model: ArmModel,
        neurons: Neurons,
        path: PtpPath,
        readout: ReadoutConfig,
        should_stop: Callable[[], bool] | None = None,
    ) -> ReadoutResult: ...


READOUTS: dict[str, Readout] = {}
"""Readout name -> function (registered by :func:`readout`, in this module's order)."""


def readout(name: str) -> Callable[[Readout], Readout]:
    """Register the decorated function as the readout ``name``."""

    def register(fn: Readout) -> Readout:
        READOUTS[name] = fn
        return fn

    return register


@readout("waypoints")
def waypoints(
    model: ArmModel,
    neurons: Neurons,
    path: PtpPath,
    readout: ReadoutConfig,
    should_stop: Callable[[], bool] | None = None,
) -> ReadoutResult:
    """Every neuron is a waypoint, sorted along the path by the path point nearest its tool
    tip (the paper's section 3.2, "rearranged monotonously").

    Nothing is resampled. A neuron that cannot serve on the trajectory's branch is dropped
    (``waypoints_dropped``). On an arm without a named branch each neuron's own pose is first
    reached again from its predecessor's configuration (the refined readout's solver and
    continuation, with the neurons' poses as targets: every waypoint keeps its neuron's pose,
    and consecutive ones agree in a redundant arm's null space and in their IK branch), then a
    neuron that would still leave the branch the others follow is dropped
    (:func:`somik.continuity.continuous_waypoints`); ``readout.continuity_m_per_rad`` 0 keeps
    the neurons' own angles and every neuron (the paper's)."""
    ok = neurons.usable
    keep = np.flatnonzero(ok)[np.argsort(neurons.s[ok], kind="stable")]
    own = model.own_targets(neurons, keep)
    if own is not None and readout.continuity_m_per_rad > 0 and len(keep) > 1:
        # each neuron's own pose reached again from its predecessor's configuration
        state = neurons.state.copy()
        state[keep] = model.refine(neurons.state[keep], own, neurons, readout, should_stop)
        neurons = dataclasses.replace(neurons, state=state)
    if model.matching_rows(neurons) is not None:
        kept = continuous_waypoints(neurons.state[keep], neurons.dist[keep],
                                    model.wrapping_joints(), readout.continuity_m_per_rad,
                                    should_stop)
        ok = np.zeros_like(ok)
        ok[keep[kept]] = True
        keep = keep[kept]
    t = model.targets(path, neurons.s[keep])
    q = model.joint_path(neurons.state[keep], t)
    stop_if_asked(should_stop, "readout")
    counts = {
        "branch_replaced": float(np.count_nonzero(neurons.flipped & ok)),
        "waypoints_dropped": float(np.count_nonzero(~ok)),
    }
    return ReadoutResult(t, q, model.reachable(q, t, neurons, readout, None, should_stop), counts)


def _looked_up(
    model: ArmModel, neurons: Neurons, path: PtpPath, readout: ReadoutConfig,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[Targets, np.ndarray, np.ndarray, dict[str, float]]:
    """``readout.samples`` evenly spaced samples, each with its best-matching unit's angles on
    the branch (a unit that cannot serve on it: the best-matching one that can); on an arm
    without a named branch the units chosen along the whole path at once, so that they stay
    on one branch (:func:`somik.continuity.continuous_units`). Returns the targets, the held
    angles (each sample its unit's) and the lookup's angles (on an arm without a named branch
    with ``readout.lookup_angles`` interpolated, :func:`somik.continuity.through_units`; else
    the held ones), and the counts."""
    t = model.targets(path, path.samples(readout.samples))
    rows = model.matching_rows(neurons)
    chosen = rows is not None and readout.continuity_m_per_rad > 0
    if chosen:
        bmu = continuous_units(rows, neurons.state, t.match, model.wrapping_joints(),
                               readout.continuity_m_per_rad, should_stop)
    else:
        bmu = model.units(neurons, t, should_stop=should_stop)
    state = neurons.state[bmu]
    bad = ~neurons.usable[bmu]
    if np.any(bad) and np.any(neurons.usable):
        state[bad] = neurons.state[model.units(neurons, t.take(bad), neurons.usable,
                                               should_stop)]
    counts = {"branch_replaced": float(np.count_nonzero(neurons.flipped[bmu]))}
    stop_if_asked(should_stop, "readout")
    held = model.joint_path(state, t)
    q = held
    if chosen and readout.lookup_angles == "interpolated":
        q = through_units(held, t.s, bmu)
    return t, held, q, counts


@readout("lookup")
def lookup(
    model: ArmModel,
    neurons: Neurons,
    path: PtpPath,
    readout: ReadoutConfig,
    should_stop: Callable[[], bool] | None = None,
) -> ReadoutResult:
    """Evenly spaced path samples, each taking the angles of its best-matching unit.

    As many samples as ``readout.samples``. On an arm without a named branch the angles move
    from one chosen unit to the next between the samples they win (``readout.lookup_angles``);
    reachability is tested from the held units' angles, the refined readout's starts, so both
    flag the same samples."""
    t, held, q, counts = _looked_up(model, neurons, path, readout, should_stop)
    stop_if_asked(should_stop, "readout")
    return ReadoutResult(t, q, model.reachable(held, t, neurons, readout, None, should_stop),
                         counts)


@readout("refined")
def refined(
    model: ArmModel,
    neurons: Neurons,
    path: PtpPath,
    readout: ReadoutConfig,
    should_stop: Callable[[], bool] | None = None,
) -> ReadoutResult:
    """The lookup, then damped least-squares steps on the exact forward kinematics started from
    the SOM's answer, joint limits kept (beyond the paper)."""
    t, q0, _, counts = _looked_up(model, neurons, path, readout, should_stop)
    stop_if_asked(should_stop, "readout")
    q = model.refine(q0, t, neurons, readout, should_stop, counts)
    return ReadoutResult(t, q, model.reachable(q, t, neurons, readout, q, should_stop), counts)


def describe() -> dict[str, str]:
    """What each registered readout does, name -> the first paragraph of its docstring on one
    line (the words ``--readout``'s help and the GUI's Readout hint show), in the registry's
    order."""
    out = {}
    for name, fn in READOUTS.items():
        first = (fn.__doc__ or "").strip().split("\n\n")[0]
        out[name] = " ".join(first.replace("``", "").split())
    return out


def describe_text() -> str:
    """:func:`describe` as one text: ``name: what it does`` for each readout."""
    return " ".join(f"{name}: {text}" for name, text in describe().items())
