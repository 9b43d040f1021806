"""What a tab shows besides the experiment: the view's own state, and the flags that say which
part of it changed (the streams report them with the experiment's
:class:`~somik.experiment.Changed`)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .scene import SHOW_GROUPS


class Shown(enum.Flag):
    """What changed in the view (not in the experiment)."""

    NOTHING = 0
    PLAY_TIME = enum.auto()
    """The tracking run's playback time (its slider, the arm, ghost and trail)."""
    PLAYING = enum.auto()
    """Playback started or stopped."""
    REPLAYING = enum.auto()
    """The learning replay started or stopped."""
    RECORDING = enum.auto()
    """A scene recording started or stopped."""
    FRAME = enum.auto()
    """A recorded lattice of the timeline is on screen (scrubbed or replayed)."""
    HANDLES = enum.auto()
    """How the handles move (3D mode)."""


ARM_WHILE_LEARNING = {
    "best unit": "posed at the best-matching unit of each step (the angles the neuron holds)",
    "hidden": "hidden, so the lattice under it shows (it comes back to play a tracking run)",
}
"""What the arm shows while the lattice is on screen (the Show folder's choice), in words."""


@dataclass
class ViewState:
    """The view's settings and positions (the widgets show them; none is saved in a config)."""

    shown: dict[str, bool] = field(default_factory=lambda: dict.fromkeys(SHOW_GROUPS, True))
    """Show group -> shown (the Show checkboxes; kept when the scene is rebuilt)."""
    lesson_pace: bool = True
    """Stream learning at lesson pace (every schedule phase the same screen time)."""
    slow_steps: bool = False
    """Stream learning one iteration at a time, each on screen for ``slow_step_s``: the sample,
    its best unit, the neighbourhood and the neurons' moves, at a pace a class can follow."""
    speed: int = 50
    """Iterations per learning frame (when not at lesson pace)."""
    replay_speed: float = 1.0
    play_t: float = 0.0
    """Time of the tracking run on screen, s."""
    play_speed: float = 1.0
    loop: bool = False
    mode_3d: bool = False
    """The handles move freely in 3D (else in the path's arm plane)."""
    show_wrist: bool = False
    arm_while_learning: Literal["best unit", "hidden"] = "best unit"
    """What the arm shows while the lattice is on screen (see :data:`ARM_WHILE_LEARNING`)."""
    shown_iteration: int | None = None
    """The timeline iteration on screen while scrubbing or replaying (None: the live one)."""
    playing: bool = False
    replaying: bool = False
    recording: bool = False
    presenting: bool = False
    """Presentation mode: a head-on camera on the arm plane, larger text and plots."""


def head_on_camera(
    p_world: np.ndarray, azimuth: float, fov_rad: float, aspect: float, fill: float,
    left_share: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A camera that looks at the arm plane of ``azimuth`` (rad) head-on, along its normal,
    with the z axis up and the arm's forward to the right, framing points ``p_world (K, 3)``
    (the arm, the path) to fill ``fill`` of the view's height, or less where the view's width
    (the ``left_share`` of it the GUI panel leaves, at ``aspect`` width / height) is the
    tighter bound; they are centred in that share. Returns (position (3,), look_at (3,)), m."""
    p = np.asarray(p_world, dtype=float).reshape(-1, 3)
    u = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])  # in the plane, forward
    n = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])  # the plane's normal
    z = np.array([0.0, 0.0, 1.0])
    h, v = p @ u, p[:, 2]
    height, width = max(float(np.ptp(v)), 1e-3), max(float(np.ptp(h)), 1e-3)
    t = math.tan(fov_rad / 2.0)
    view_width = aspect * left_share
    d = max(height / (2.0 * t * fill), width / (2.0 * t * view_width * fill))
    centre = (u * (h.min() + h.max()) / 2.0 + z * (v.min() + v.max()) / 2.0
              + n * float(np.mean(p @ n)))
    # the share's centre is off the view's centre by (1 - left_share) / 2 of its width
    look_at = centre + u * (1.0 - left_share) * aspect * t * d
    return look_at - n * d, look_at
