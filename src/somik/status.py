"""The status line, derived from an experiment's state and what its view is doing.

Nothing sets the status line: :func:`status_line` reads it off the state every time it is
shown (the lattice's iteration and run length, the learned trajectory, the tracking run and
whether it is stale) and off an :class:`Activity` (what the view is doing: learning, replaying
or scrubbing the learning run, simulating, playing, recording, tuning). So it cannot say
"tracked" beside a tab that says "No tracking run", or "replay finished" after a new lattice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Activity:
    """What the view of an experiment is doing (none of it is the experiment's state)."""

    learning: bool = False
    """A learning run is streaming."""
    simulating: bool = False
    """A tracking run is being simulated."""
    playing: bool = False
    """The tracking run is playing."""
    play_t: float = 0.0
    """Time of the tracking run on screen, s."""
    replaying: bool = False
    """The recorded learning run is replaying."""
    shown_iteration: int | None = None
    """The recorded iteration on screen (None: the live lattice)."""
    recording_s: float | None = None
    """Seconds of the 3D scene recorded so far (None: not recording)."""
    tuning: str | None = None
    """How far a schedule search is, in words (None: no search running)."""


def learning_part(exp: Any, activity: Activity) -> str:
    """What the lattice is: learning, replayed, scrubbed, unlearned, paused or learned."""
    engine = exp.engine
    done, total = (engine.iteration, engine.total) if engine is not None else (0, 0)
    if activity.learning and done < total:
        return f"learning ({total} iterations)"
    if activity.replaying:
        return f"replaying the learning run ({done} of {total} iterations learned)"
    if activity.shown_iteration is not None and activity.shown_iteration < done:
        return (f"showing the lattice at iteration {activity.shown_iteration} of the "
                f"{done} learned")
    if done == 0 and exp.trajectory is None:
        why = f" ({exp.new_lattice_cause})" if exp.new_lattice_cause else ""
        return f"not learned yet{why}: press Learn"
    if done < total:
        return f"paused at iteration {done} of {total}: Learn continues, Track uses it"
    return f"learned: {done} iterations"


def tracking_part(exp: Any, activity: Activity) -> str | None:
    """What the tracking run is: simulating, playing, stale, tracked, or none to speak of."""
    if activity.simulating:
        return "tracking: simulating (Pause stops it)"
    result = exp.result
    if result is None:
        learned = exp.trajectory is not None and not activity.learning
        scrubbed = activity.shown_iteration is not None and activity.shown_iteration < (
            exp.engine.iteration if exp.engine is not None else 0)
        return "press Track" if learned and not scrubbed else None
    end = float(result.t[-1])
    if exp.tracking_stale:
        return "tracking run stale (a tracking setting changed): press Track"
    if activity.playing:
        return f"playing the tracking run ({end:.2f} s)"
    if activity.play_t >= end - 1e-9:
        return f"tracked ({end:.2f} s): Play again, or scrub Time (s)"
    if activity.play_t > 0.0:
        return f"tracking run at t = {activity.play_t:.2f} of {end:.2f} s: press Play"
    return f"tracked ({end:.2f} s): press Play"


def status_line(exp: Any, activity: Activity = Activity()) -> str:
    """The status line of ``exp`` (an :class:`~somik.experiment.Experiment`) under
    ``activity``: the lattice's part, the tracking run's, then recording and tuning."""
    parts = [learning_part(exp, activity), tracking_part(exp, activity)]
    if activity.recording_s is not None:
        parts.append(f"recording the scene ({activity.recording_s:.0f} s so far)")
    if activity.tuning is not None:
        parts.append(f"tuning: {activity.tuning}")
    return "; ".join(p for p in parts if p)
