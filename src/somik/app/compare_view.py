"""A tab's comparison in its 3D view: the second run follows the tab's own experiment and is
drawn beside it (:mod:`somik.app.compare_scene`), at the iteration and the playback time the
tab shows.

The session holds one :class:`CompareView` while Compare is on (``Session.companion``) and asks
it to draw wherever it draws the first run: each lattice frame (a learning frame, a scrubbed or
replayed one, a frame of a saved replay), each tracking frame, and a rebuilt scene (a recording
starts). The second run's tracking simulation runs on a thread of its own whenever the first
has a tracking run the second lacks. Everything here holds the session's state lock (``lock``)
as the session's drawing does.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from somik.compare import Comparison, Second
from somik.errors import SomikError, Stopped
from somik.experiment import Changed, Experiment
from somik.som import Snapshot

from .compare_scene import CompareScene, beside
from .options import StreamOptions
from .view import Shown, ViewState
from .worker import LatestJob


class CompareHost(Protocol):
    """What a comparison asks of its session."""

    exp: Experiment
    lock: threading.RLock
    view: ViewState
    options: StreamOptions
    closed: bool
    name: str
    client: Any
    arm: Any

    def report(self, changed: Changed, shown: Shown = Shown.NOTHING,
               streaming: bool = False) -> None: ...
    def report_error(self, exc: BaseException) -> None: ...


SIDE_BY_SIDE_M = 1.3
"""How far apart the two runs stand side by side, in the arm's size (the bundled arm reaches
about 1 m): their lattices and arms do not overlap."""


class CompareView:
    """The second run of one tab (see the module's docstring).

    Args:
        host: The session.
        second: The second configuration.
        on_change: Called (holding ``lock``) when the second run changed what the Compare tab
            shows (its lattice, trajectory or tracking run).
    """

    def __init__(self, host: CompareHost, second: Second,
                 on_change: Callable[[], None] = lambda: None) -> None:
        self.host = host
        options = host.options
        self.comparison = Comparison(host.exp, second, timeline_frames=options.timeline_frames,
                                     timeline_bytes=options.timeline_bytes)
        self.overlaid = False
        self.on_change = on_change
        self.scene = self._new_scene()
        self.tracker = LatestJob(f"somik-compare-track-{host.name}", self._track_job,
                                 host.report_error)

    @property
    def second(self) -> Experiment:
        return self.comparison.second

    def _new_scene(self) -> CompareScene:
        host = self.host
        return CompareScene(host.client, host.arm.drawing, host.exp.chain.joint_names,
                            host.arm.setup.scale)

    def rebuild(self) -> None:
        """The session's scene was made again (its nodes are gone): make the second's, drawn."""
        self.scene = self._new_scene()
        self.draw_lattice()
        if self.host.exp.result is not None:
            self.draw_track()

    def close(self) -> None:
        """Compare is off, or the tab closed: the second run's nodes and thread go."""
        self.tracker.close()
        if not self.host.closed:
            self.scene.remove()

    def set_second(self, second: Second) -> None:
        """Compare with another configuration (ConfigError: refused, nothing changed)."""
        self.comparison.set_second(second)
        self.draw_lattice()

    def set_overlaid(self, on: bool) -> None:
        """Draw the second run over the first (on) or beside it."""
        self.overlaid = bool(on)
        self._place()

    def _place(self) -> None:
        exp = self.host.exp
        distance = 0.0 if self.overlaid else SIDE_BY_SIDE_M * self.host.arm.setup.scale
        self.scene.place(beside(exp.azimuth(), distance))
        scale = self.host.arm.setup.scale
        above = np.array([0.0, 0.0, 1.25 * scale])  # over the arm's base, in each run's frame
        raised = above + np.array([0.0, 0.0, 0.1 * scale if self.overlaid else 0.0])
        self.scene.name(*self.comparison.names, above, raised)

    def frame_both(self) -> None:
        """Point the camera at both runs from in front of the arm and to the side, so the two
        arms side by side and their arm planes show."""
        exp, camera = self.host.exp, self.host.client.camera
        scale, azimuth = self.host.arm.setup.scale, exp.azimuth()
        forward = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        middle = 0.5 * beside(azimuth, SIDE_BY_SIDE_M * scale) + np.array([0.0, 0.0, 0.55 * scale])
        position = middle + scale * (1.5 * forward - 2.2 * beside(azimuth, 1.0)
                                     + np.array([0.0, 0.0, 0.3]))
        camera.up_direction = (0.0, 0.0, 1.0)
        camera.position = tuple(map(float, position))
        camera.look_at = tuple(map(float, middle))

    def shown_snapshot(self) -> Snapshot | None:
        """The second's lattice at the iteration on screen (a recorded one while scrubbing or
        replaying: the latest at or before it)."""
        second, it = self.second, self.host.view.shown_iteration
        if it is None or second.timeline is None:
            return second.snapshot
        return second.timeline.frame(second.timeline.index(it))

    def draw_lattice(self) -> None:
        """Bring the second run in step with the first and draw it (holds ``lock``)."""
        host = self.host
        first = host.exp.snapshot  # measured this frame: the second's is measured too
        measure = first is None or first.metrics_iteration == first.iteration
        changed = self.comparison.follow(should_stop=lambda: host.closed, measure=measure)
        if changed & (Changed.TRACKING | Changed.TRAJECTORY):
            self.scene.show_tracking(None, None)
        snap = self.shown_snapshot()
        if snap is None:
            return
        second, scene = self.second, self.scene
        scene.show_path(second.path.p_world_start, second.path.p_world_end)
        scene.show_lattice(snap.p_tip)
        live = second.snapshot.iteration if second.snapshot is not None else 0
        it = host.view.shown_iteration
        current = second.trajectory is not None and (it is None or it >= live)
        scene.show_trajectory(second.trajectory.p_tip if current else None)
        if not (second.result is not None and host.exp.result is not None):
            bmu = snap.bmu
            q = (snap.q[bmu[0], bmu[1]] if snap.iteration > 0 and bmu is not None
                 else snap.q.reshape(-1, snap.q.shape[-1])[0])
            scene.show_arm(q, self._skeleton(q))
        self._place()
        if changed:
            self.on_change()

    def _skeleton(self, q: np.ndarray) -> np.ndarray:
        frames = self.second.chain.fk(np.asarray(q, dtype=float))
        return np.concatenate([np.zeros((1, 3)), frames[:, :3, 3]])

    def draw_track(self) -> None:
        """The second's arm and trail at the playback time (the first's time axis; a shorter
        run stays at its end), holds ``lock``."""
        r = self.second.result
        if r is None:
            return
        t = np.asarray(r.t)
        k = int(np.clip(np.searchsorted(t, self.host.view.play_t), 0, len(t) - 1))
        q = np.asarray(r.q[k])
        self.scene.show_arm(q, self._skeleton(q))
        self.scene.show_tracking(np.asarray(r.p_tip_ref), np.asarray(r.p_tip[: k + 1]))

    def follow_tracking(self) -> None:
        """The first's tracking run changed: track the second too, or drop its run (holds
        ``lock``)."""
        first, second = self.host.exp, self.second
        if first.result is None:
            if second.result is not None:
                second.clear_tracking()
                self.scene.show_tracking(None, None)
                self.on_change()
            return
        self.comparison.follow(should_stop=lambda: self.host.closed)
        if second.result is None or second.tracked is not second.trajectory or (
                second.tracking_stale):
            try:
                trajectory = second.ready_to_track()
            except Stopped:
                return
            self.tracker.submit(trajectory)

    def _track_job(self, trajectory: Any) -> None:
        host, second = self.host, self.second
        try:
            result = second.simulate(trajectory, should_stop=lambda: host.closed)
        except Stopped:
            return
        except SomikError as exc:
            host.report_error(exc)
            return
        with host.lock:
            if host.closed or self.second is not second:
                return
            second.accept_tracking(result, trajectory)
            second.notes.clear()
            self.on_change()
            host.report(Changed.NOTHING, Shown.PLAY_TIME)
