"""One browser tab: its configuration, engine, learned trajectory, tracking run, scene and GUI.

A :class:`Session` is created for every client that connects and closed when it disconnects.
Its logic lives in plain methods (``learn``, ``pause``, ``step``, ``reset``, ``track``,
``toggle_play``, ``set_path``, ...); the widgets of :mod:`somik.app.panels` call them, and the
headless tests drive them through those widgets' handles.

Threads and locks:

- A tab's GUI events run one at a time, in the order the tab sent them, on the session's
  ``gui_queue`` thread (viser alone would run them concurrently on its thread pool, so a stale
  value or click could land after a newer one). A value set on the server (the session showing
  its state, a test driving a widget) runs its callback at once on the setting thread. Each
  holds ``gui_lock`` (re-entrant: a callback that restores a widget's last valid value fires that
  widget's callback again on the same thread) while it changes the session.
- Learning, playback, live re-learn and the tracking simulation run on the session's own threads
  (:mod:`somik.app.worker`), never in a callback. They take ``lock`` (the state lock) for each
  frame; a frame lasts a few milliseconds, so a callback never waits longer than that.
- Lock order: ``gui_lock`` before ``lock``. A callback pauses a frame loop (waiting for the
  frame in flight) before it takes ``lock``, never while holding it.

Angles are radians inside; degrees appear only in the widgets (and in ``PathConfig.*_deg``).
"""

from __future__ import annotations

import dataclasses
import math
import re
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import viser

from somik.config import (
    DERIVED,
    MAX_CONFIG_BYTES,
    LearningConfig,
    PathConfig,
    SomikConfig,
    dumps_config,
    is_derived,
    loads_config,
    per_joint,
)
from somik.errors import ConfigError, SomikError, Stopped, one_line
from somik.models import ArmModel, model_for
from somik.models.plane import ArmPlane
from somik.orientation import matrix_to_rpy_deg, quaternion_to_matrix, rotation_error_angle
from somik.path import PtpPath
from somik.readout import read_out
from somik.robot import DEFAULT_TOOL_FRAME, Chain, end_links, load_urdf_model
from somik.schedule import PRESETS, apply_preset
from somik.som import Snapshot, SomEngine
from somik.timeline import Timeline, lesson_pace
from somik.tracking import check_drive, resolve_drive, simulate

from .arm_drawing import ArmDrawing
from .budget import FrameBudget, RateLimit
from .panels import Panels
from .scene import SHOW_GROUPS, Recorder, SessionScene
from .worker import FrameLoop, LatestJob, SerialQueue


def without_folders(text: str) -> str:
    """``text`` with every absolute path cut to its last part (``/srv/arms/ur5/ur5.urdf`` ->
    ``ur5.urdf``): a tab is told which of the server's files a message is about, not where the
    server keeps them."""
    return re.sub(r"(?<![\w.~])/(?:[^/\s'\"]+/)+", "", text)


@dataclass(frozen=True)
class StreamOptions:
    """How a session streams to its browser tab. These shape the picture, not the experiment, so
    they are the server's options rather than part of the TOML configuration."""

    frame_rate_hz: float = 50.0
    """Target rate of the learning and playback streams, frames/s."""
    arm_rate_hz: float = 15.0
    """Most arm poses a second while the lattice streams (the arm follows the best unit)."""
    readout_interval_s: float = 0.05
    """Least time between two updates of the progress bar and readouts while streaming, s."""
    plot_interval_s: float = 0.1
    """Least time between two updates of the live error plot while streaming, s."""
    plot_points: int = 400
    """Most points sent per tracking plot curve (the simulation's samples are thinned to this;
    the learning error plot shows the timeline's frames)."""
    max_stream_bytes_per_s: float = 8e6
    """Budget of the lattice stream per tab, bytes/s: a lattice whose full frame would exceed
    it at ``frame_rate_hz`` is sent compact (positions as float16, its edges as one wireframe
    mesh on the neurons: 10^4 neurons take 0.18 MB a frame instead of 0.6 MB), and drawn at
    fewer frames/s if even that exceeds it; a 10x10 lattice (6 kB) is never held back."""
    max_recording_s: float = 120.0
    """Longest scene recording kept for the HTML replay, s."""
    server_frames_per_s: float = 600.0
    """Frames/s the server streams for all its tabs together, shared equally by the tabs
    streaming (each at most ``frame_rate_hz``): 20 learning tabs get at most 30 each."""
    frames_at_once: int = 1
    """Most tabs' frames in progress at once on the server (the others wait their turn, at
    most 0.1 s, so one tab's long frame, a 100x100 lattice at 1000 iterations a frame, holds
    the others back that long at most): each tab's frame thread competing for the one
    interpreter left viser's event loop, which sends every tab's frames, one turn in 21 with
    20 tabs."""
    metrics_rate_hz: float = 10.0
    """Most lattice-metric measurements a second while streaming (only for frames drawn, and
    in at most a quarter of the time: on a 100x100 lattice one takes seconds)."""
    max_recording_bytes: float = 50e6
    """Most lattice data a recording holds, bytes (with the duration, bounds its memory)."""
    timeline_frames: int = 400
    """Most snapshots a learning run's timeline keeps (log-spaced, see somik.timeline)."""
    timeline_bytes: float = 64e6
    """Most bytes of lattice snapshots a timeline keeps (a large lattice gets fewer frames)."""
    lesson_phase_s: float = 4.0
    """Screen time of each schedule phase at lesson pace, s (Table 1: 0-1000 in 12 s)."""
    replay_frames_per_s: float = 25.0
    """Recorded frames shown per second by Replay at 1x."""


@dataclass
class SharedArm:
    """What every session of one server shares (read-only).

    Attributes:
        config: The configuration the server started with (each session starts from it).
        chain: The serial chain (frozen).
        plane: The arm plane the scene draws the path and the workspace in, as the arm model
            of the configuration gives it (:meth:`~somik.models.base.ArmModel.plane`), or None
            (3D handles, no outline).
        model: yourdfpy model with its visual meshes (or None: nothing to draw).
        drawing: What each tab draws of ``model`` and poses on its own (or None).
        warnings: Messages about the URDF (meshes left out), shown to each new session.
    """

    config: SomikConfig
    chain: Chain
    plane: ArmPlane | None
    model: Any
    drawing: ArmDrawing | None
    warnings: tuple[str, ...] = ()
    tool_frames: tuple[str, ...] = ()
    """The end links offered as the tool frame (the chain's first; the others end chains of
    the same joints), one only where the tree does not branch."""

    @classmethod
    def load(cls, config: SomikConfig) -> SharedArm:
        """Load the arm of ``config.robot`` (the bundled arm when ``urdf`` is empty).

        Raises:
            UrdfError: the URDF cannot be read as a serial chain.
        """
        from somik.arms import arm_setup, resolve_robot
        from somik.data import bundled_urdf

        config = resolve_robot(config)
        urdf = Path(config.robot.urdf) if config.robot.urdf else bundled_urdf()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model = load_urdf_model(
                urdf, build_scene_graph=True, load_meshes=True,
                package_path=config.robot.package_path,
            )
            links = end_links(model, urdf)
            if config.robot.tool_frame == DEFAULT_TOOL_FRAME and len(links) > 1 and (
                    DEFAULT_TOOL_FRAME not in links):  # a branched tree: its first end link
                first = next(iter(links))
                config = replace(config, robot=replace(config.robot, tool_frame=first))
                warnings.warn(
                    f"URDF {urdf} branches and names no tool frame; the tool point is the end "
                    f"link {first!r} (choose another under Path > Tool frame)", stacklevel=1,
                )
            config, chain = arm_setup(config)  # a foreign arm's default path
        messages = tuple(str(w.message) for w in caught)
        if model.scene is None or len(model.scene.geometry) == 0:
            model = None  # nothing to draw: the scene shows a line skeleton of the chain
        frames = (chain.tool_frame, *(name for name, joints in links.items()
                                      if joints == chain.joint_names and name != chain.tool_frame))
        drawing = None if model is None else ArmDrawing.from_model(model)
        return cls(config, chain, _plane_of(config, chain), model, drawing, messages, frames)

    def with_tool_frame(self, tool_frame: str) -> SharedArm:
        """The same arm and model with another of its :attr:`tool_frames` as the tool point
        (its own default path where the arm is not the paper's).

        Raises:
            ConfigError: ``tool_frame`` is not one of :attr:`tool_frames`.
        """
        from somik.arms import arm_setup

        if tool_frame not in self.tool_frames:
            raise ConfigError(
                f"tool frame {tool_frame!r} is not an end link of this arm; choose one of "
                f"{', '.join(self.tool_frames)}"
            )
        base = replace(self.config, robot=replace(self.config.robot, tool_frame=tool_frame),
                       path=PathConfig())
        config, chain = arm_setup(base)
        if config.path == PathConfig():  # the bundled arm keeps its configured path
            config = replace(config, path=self.config.path)
        return replace(self, config=config, chain=chain, plane=_plane_of(config, chain))


def _plane_of(config: SomikConfig, chain: Chain) -> ArmPlane | None:
    """The arm plane of the configuration's model, its workspace outline computed (once per
    server)."""
    plane = model_for(chain, PtpPath.from_config(config.path), config.learning).plane()
    if plane is not None:
        _ = plane.outline
    return plane


class Session:
    """The state and logic of one browser tab.

    Args:
        client: The tab's viser client handle.
        arm: What the server's sessions share.
        options: How to stream (default :class:`StreamOptions`).
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        arm: SharedArm,
        options: StreamOptions | None = None,
        budget: FrameBudget | None = None,
    ) -> None:
        self.client = client
        self.arm = arm
        self.options = options or StreamOptions()
        self.budget = budget or FrameBudget(
            self.options.server_frames_per_s, self.options.frame_rate_hz
        )
        """The server's frame budget this tab's streams share (:mod:`somik.app.budget`)."""
        self.metrics_rate = RateLimit(self.options.metrics_rate_hz)
        """Lattice metrics measured while learning (``count``: how many so far)."""
        self.chain = arm.chain
        self.config = arm.config
        self.gui_lock = threading.RLock()
        self.lock = threading.RLock()
        self.closed = False
        self.halt = threading.Event()
        self._streaming = False
        """Whether the learning frame in progress was started by the running stream."""
        """Set by Pause: the live re-learn in progress stops after its current slice (a few tens
        of milliseconds); cleared by the next path change or re-learn asked for."""
        self.path = PtpPath.from_config(self.config.path)
        self.engine: Any = None
        self.snapshot: Any = None
        self.trajectory: Any = None
        self.result: Any = None
        self.p_reference: np.ndarray | None = None
        self.timeline: Timeline | None = None
        """Snapshots of the current learning run (scrubbed by Learning time, played by Replay)."""
        self.shown_iteration: int | None = None
        """The timeline iteration on screen while scrubbing or replaying (None: the live one)."""
        self.lesson_pace = True
        """Stream learning at lesson pace (every schedule phase the same screen time)."""
        self._pace: np.ndarray | None = None
        self._pace_k = 0
        self.replay_speed = 1.0
        self._replay_pos = 0.0
        self._run_id = 0
        """Counts the trajectories: a tracking run in flight for an older one is dropped."""
        self._track_asked = 0
        """Counts the presses of Track: a simulation for an earlier one stops at its next slice."""
        self.track_halt = threading.Event()
        """Set by Pause: the tracking simulation in progress stops after its current slice of
        control ticks (milliseconds) and its partial run is dropped; cleared by Track."""
        self.tracking_stale = False
        """The tracking run on screen was simulated with other tracking settings."""
        self.shown: dict[str, bool] = dict.fromkeys(SHOW_GROUPS, True)
        """Show group -> shown (the Show checkboxes; kept when the scene is rebuilt)."""
        self.status = "ready"
        self.play_t = 0.0
        self.play_speed = 1.0
        self.loop = False
        self.mode_3d = False
        self.live_relearn = False
        self.show_wrist = False
        self.speed = 50
        """Iterations per learning frame (when not at lesson pace)."""
        self.relearn_latency_ms: float | None = None
        """Drag event to learned path sent, ms, of the last live re-learn."""
        self.recorder: Recorder | None = None
        self._tracked: Any = None
        """The trajectory the tracking run on screen was simulated from."""
        self._replay_last = 0.0
        self._arm_posed_at = 0.0
        self._dragging = False
        self._drawn_at = 0.0

        self.gui_queue = SerialQueue(f"somik-gui-{client.client_id}", self._on_error)
        """The tab's GUI events, in arrival order (see :meth:`Panels._on_event`)."""
        self.scene = self._build_scene()
        self.panels = Panels(self)
        self.learner = FrameLoop(
            f"somik-learn-{client.client_id}", self._learn_frame, self.options.frame_rate_hz,
            self._on_error, self.budget.period_s, self.budget.slot, self._sent,
        )
        self.player = FrameLoop(
            f"somik-play-{client.client_id}", self._play_frame, self.options.frame_rate_hz,
            self._on_error, self.budget.period_s, self.budget.slot, self._sent,
        )
        self.replayer = FrameLoop(
            f"somik-replay-{client.client_id}", self._replay_frame, self.options.frame_rate_hz,
            self._on_error, self.budget.period_s, self.budget.slot, self._sent,
        )
        for loop in (self.learner, self.player, self.replayer):
            self.budget.add(loop)
        cid = client.client_id
        self.relearn = LatestJob(f"somik-relearn-{cid}", self._relearn_job, self._on_error)
        self.tracker = LatestJob(f"somik-track-{cid}", self._track_job, self._on_error)
        with self.lock:
            self._new_engine()
            self._show_path()
            self._show_snapshot()
        for message in arm.warnings:
            self.notify("URDF", message, error=True)

    # -- helpers ------------------------------------------------------------------------------

    def notify(self, title: str, body: str, error: bool = False) -> None:
        """A notification in this tab (errors stay until closed, others close after 4 s). Its
        text is made one readable line (:func:`~somik.errors.one_line`) and shows the server's
        files by name only (:func:`without_folders`)."""
        if self.closed:
            return
        self.client.add_notification(
            one_line(without_folders(title)), one_line(without_folders(body)),
            color="red" if error else None,
            auto_close_seconds=None if error else 4.0,
        )

    def _sent(self) -> bool:
        """Whether the tab has received the last frame (a stream's next frame waits for it)."""
        return self.scene.sent()

    def _on_error(self, exc: BaseException) -> None:
        self.notify("Error", f"{type(exc).__name__}: {exc}", error=True)

    def _build_scene(self) -> SessionScene:
        options = self.options
        scene = SessionScene(
            self.client, self.arm.drawing, self.chain.joint_names, self.shown,
            options.max_stream_bytes_per_s / options.frame_rate_hz,
        )

        def on_drag(which: str):
            async def callback(event: viser.TransformControlsEvent) -> None:
                position = np.array(event.target.position, dtype=float)
                wxyz = np.array(event.target.wxyz, dtype=float)
                self.drag(which, position, released=event.phase == "end", wxyz=wxyz)

            return callback

        scene.start_handle.on_update(on_drag("start"))
        scene.end_handle.on_update(on_drag("end"))
        return scene

    def _skeleton(self, q: np.ndarray) -> np.ndarray:
        """Joint origins of the arm at ``q (n,)``: root, each joint frame, tool: (n+2, 3)."""
        frames = self.chain.fk(np.asarray(q, dtype=float))
        return np.concatenate([np.zeros((1, 3)), frames[:, :3, 3]])

    def _azimuth(self) -> float:
        """The arm plane of the path (:meth:`~somik.models.plane.ArmPlane.path_azimuth`); 0
        without one."""
        return 0.0 if self.arm.plane is None else self.arm.plane.path_azimuth(self.path)

    def _into_arm_plane(self, p_world: np.ndarray) -> np.ndarray:
        """``p_world (3,)`` projected orthogonally onto the arm plane of the path (itself
        without one)."""
        if self.arm.plane is None:
            return p_world
        return self.arm.plane.into_plane(p_world, self._azimuth())

    def _axis_direction(self, phi: float, azimuth: float) -> np.ndarray:
        """World unit vector of the principal axis ``phi`` (rad from vertical) in the arm plane
        (without one: in the world x-z plane)."""
        if self.arm.plane is None:
            return np.array([math.sin(phi), 0.0, math.cos(phi)])
        return self.arm.plane.axis_direction(phi, azimuth)

    def _path_unreachable(self) -> np.ndarray:
        """Path points out of reach, (U, 3): the readout's flags once there is a trajectory,
        else the workspace outline's verdict on 101 evenly spaced points."""
        if self.trajectory is not None:
            bad = ~np.asarray(self.trajectory.reachable, dtype=bool)
            if not bad.any():
                return np.zeros((0, 3))
            return self.path.point(np.asarray(self.trajectory.s)[bad])
        if self.arm.plane is None:
            return np.zeros((0, 3))
        p = self.path.point(self.path.samples(101))
        return p[self.arm.plane.outside_workspace(p)]

    def _outline_world(self, azimuth: float) -> np.ndarray | None:
        """Segments (S, 2, 3) of the workspace outline in the arm plane at ``azimuth``."""
        return None if self.arm.plane is None else self.arm.plane.outline_world(azimuth)

    # -- showing state ----------------------------------------------------------------------

    def _show_path(self) -> None:
        """Path line, handles, axis arrows, unreachable marks and workspace (holds ``lock``)."""
        azimuth = self._azimuth()
        ends = self.path_orientation()
        # the arrows: the tool's z axis where the model learns its orientation, else phi's
        axes = (
            (ends[0][:, 2], ends[1][:, 2]) if ends is not None else
            (self._axis_direction(self.path.phi_start, azimuth),
             self._axis_direction(self.path.phi_end, azimuth))
        )
        with self.scene.frame():
            self.scene.show_path(
                self.path.p_world_start, self.path.p_world_end, *axes, self._path_unreachable()
            )
            self.scene.set_handle_mode(not self.mode_3d and self.arm.plane is not None, azimuth)
            self.scene.set_handle_rotation(ends)
            self.scene.show_workspace(self._outline_world(azimuth))
        self.panels.show_path_info()

    def _show_snapshot(self, streaming: bool = False, snap: Snapshot | None = None) -> None:
        """Lattice, arm at the best-matching unit, readouts, progress, plot (holds ``lock``):
        of ``snap`` (a timeline frame being scrubbed or replayed), default the live snapshot.
        While ``streaming`` (learning frames), the arm is posed at most ``arm_rate_hz`` times a
        second: posing the URDF costs more than the lattice and the eye does not need more."""
        self.shown_iteration = None if snap is None else snap.iteration
        snap = snap if snap is not None else self.snapshot
        if snap is None:
            return
        bmu = snap.bmu
        has_step = snap.iteration > 0 and bmu is not None
        now = time.perf_counter()
        pose_arm = (self.result is None or not self.player.running) and (
            not streaming or now - self._arm_posed_at >= 1.0 / self.options.arm_rate_hz
        )
        with self.scene.frame():
            self.scene.show_lattice(
                snap.p_tip, snap.p_wrist, tuple(bmu) if has_step else None,
                snap.neighbourhood if has_step else None, self.show_wrist,
                snap.p_world_target if has_step else None,
            )
            if pose_arm:
                self._arm_posed_at = now
                q = snap.q[bmu[0], bmu[1]] if has_step else snap.q.reshape(-1, snap.q.shape[-1])[0]
                self.scene.show_arm(q, self._skeleton(q))
            self.panels.show_learning(snap, streaming)

    def _show_trajectory(self) -> None:
        """The learned path (or none) and the path; a tracking run of another trajectory is
        cleared from the scene, the metrics and the plots (holds ``lock``)."""
        if self.result is not None and self.trajectory is not self._tracked:
            self._clear_tracking()
        with self.scene.frame():
            self.scene.show_trajectory(None if self.trajectory is None else self.trajectory.p_tip)
        self.panels.show_trajectory_info(self.trajectory)
        self._show_path()

    def _clear_tracking(self) -> None:
        """Forget the tracking run: its trail, ghost, reference, metrics and plots go until the
        next Track (holds ``lock``; a playback frame in flight sees no run and stops)."""
        self.player.pause(wait=False)
        self.result = None
        self.p_reference = None
        self._tracked = None
        self.tracking_stale = False
        self.play_t = 0.0
        with self.scene.frame():
            self.scene.show_ghost(None, None)
            self.scene.show_tracking(None, None)
        self.panels.clear_tracking()

    # -- configuration changes (called by the widgets; raise SomikError on bad values) --------

    def _check(self, config: SomikConfig) -> SomikConfig:
        check_drive(self.chain, config.tracking, config.motors)
        return config

    def set_tool_frame(self, tool_frame: str) -> None:
        """Make another end link of a branched tree the tool point (one of
        ``arm.tool_frames``): the lattice starts again; a path still at the arm's default
        becomes the new tool point's default path."""
        if tool_frame == self.chain.tool_frame:
            return
        arm = self.arm.with_tool_frame(tool_frame)  # ConfigError: not an end link
        path_cfg = arm.config.path if self.config.path == self.arm.config.path else None
        self.learner.pause()
        with self.lock:
            self.arm, self.chain = arm, arm.chain
            self.config = replace(self.config, robot=arm.config.robot)
            path_cfg = path_cfg or self.config.path
            self._apply_path(path_cfg, PtpPath.from_config(path_cfg))
            self.status = f"tool frame {tool_frame}: press Learn"

    def set_path(self, **changes: Any) -> None:
        """Change the path (``start``, ``end`` (3,) m, ``phi_start_deg``, ``phi_end_deg``)."""
        path_cfg = replace(self.config.path, **changes)  # validates: ConfigError
        path = PtpPath.from_config(path_cfg)
        if path_cfg == self.config.path:
            return
        self._apply_path(path_cfg, path)

    def _apply_path(self, path_cfg: PathConfig, path: PtpPath, t0: float | None = None) -> None:
        self._pause_learning()
        with self.lock:
            self.config = replace(self.config, path=path_cfg)
            self.path = path
            self.trajectory = None
            if self.live_relearn and self.relearn.on_thread():  # a drag: learn it right here
                self._relearn_now()
            elif self.live_relearn:
                self._show_path()
                self.halt.clear()
                self.relearn.submit(
                    ("relearn", None, time.perf_counter() if t0 is None else t0, True, None)
                )
            else:
                self._new_engine()
                self._show_snapshot()
                self._show_trajectory()
                self.status = "path changed: press Learn"
        self.panels.sync_path()
        self.panels.show_status()

    def path_model(self) -> ArmModel:
        """The arm model that learns the current path: the engine's, or (before the engine
        has it) the one :func:`~somik.models.model_for` gives."""
        model = getattr(self.engine, "model", None)
        if model is None or self.engine.path is not self.path:
            model = model_for(self.chain, self.path, self.config.learning)
        return model

    def path_orientation(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The tool orientation the arm model learns at the path's start and end, two (3, 3)
        rotations (world frame), or None for a model that learns none (its handles only
        move)."""
        R = self.path_model().targets(self.path, np.array([0.0, 1.0])).R_world_tool
        return None if R is None else (R[0], R[1])

    def tool_rpy_deg(self) -> tuple[tuple[float, float, float], ...] | None:
        """The tool's roll, pitch, yaw at the path's start and end, degrees: the path's own
        where it gives them, else those of the orientation the model keeps; None for a model
        that learns no orientation."""
        ends = self.path_orientation()
        if ends is None:
            return None
        path_cfg = self.config.path
        if path_cfg.has_orientation:
            return path_cfg.rpy_start_deg, path_cfg.rpy_end_deg
        return tuple(tuple(float(a) for a in matrix_to_rpy_deg(R)) for R in ends)

    def _with_rpy(
        self, path_cfg: PathConfig, which: str, rpy_deg: tuple[float, float, float]
    ) -> PathConfig:
        """``path_cfg`` with the tool's roll, pitch, yaw at end ``which`` (``start`` or
        ``end``) set to ``rpy_deg``; the other end keeps the orientation it has (validates:
        ConfigError)."""
        rpy = self.tool_rpy_deg()
        if rpy is None:
            raise SomikError("this arm learns no tool orientation (its path has none)")
        both = list(rpy)
        both[0 if which == "start" else 1] = tuple(rpy_deg)
        return replace(path_cfg, rpy_start_deg=both[0], rpy_end_deg=both[1])

    def set_tool_rpy(self, which: str, rpy_deg: tuple[float, float, float]) -> None:
        """The tool's roll, pitch, yaw (degrees) at the path's ``start`` or ``end`` typed in;
        the other end keeps its orientation."""
        path_cfg = self._with_rpy(self.config.path, which, rpy_deg)
        path = PtpPath.from_config(path_cfg)
        if path_cfg == self.config.path:
            return
        self._apply_path(path_cfg, path)

    def _turned(
        self, path_cfg: PathConfig, which: str, wxyz: np.ndarray | None
    ) -> PathConfig:
        """``path_cfg`` with the orientation handle ``which`` was turned to (``wxyz``, the
        handle's quaternion (w, x, y, z)) as its roll-pitch-yaw, where the handles turn and the
        turn is new; the other end keeps the orientation it has."""
        ends = self.path_orientation()
        if ends is None or wxyz is None or wxyz.shape != (4,) or not np.all(np.isfinite(wxyz)):
            return path_cfg
        R = quaternion_to_matrix(np.roll(wxyz, -1))  # (x, y, z, w)
        if rotation_error_angle(R, ends[0 if which == "start" else 1]) < 1e-6:
            return path_cfg
        return self._with_rpy(path_cfg, which, tuple(float(a) for a in matrix_to_rpy_deg(R)))

    def drag(
        self, which: str, p_world: np.ndarray, released: bool = False,
        wxyz: np.ndarray | None = None,
    ) -> None:
        """Handle ``which`` was dragged to ``p_world (3,)`` (``released``: the drag ended), and
        turned to ``wxyz`` (its quaternion (w, x, y, z), for a model that learns the tool's
        orientation); the path follows, off the event loop. Drag events coalesce: the latest
        wins."""
        try:
            p = np.asarray(p_world, dtype=float).reshape(-1).copy()
        except (TypeError, ValueError):
            self.notify("Path", f"a handle position must be 3 numbers (x, y, z) in m, got "
                        f"{p_world!r}", error=True)
            return
        self.halt.clear()
        self.relearn.submit((which, p, time.perf_counter(), released, wxyz))

    def _relearn_job(
        self, arg: tuple[str, np.ndarray | None, float, bool, np.ndarray | None]
    ) -> None:
        which, p, t0, released, wxyz = arg
        self._dragging = which != "relearn" and not released
        if which == "relearn":
            with self.lock:
                if self.closed:
                    return
                self._relearn_now()
            self.relearn_latency_ms = 1000.0 * (time.perf_counter() - t0)
            self.panels.show_status()
            return
        assert p is not None
        with self.gui_lock:
            try:
                # the CLI's rules first (3 finite numbers within range), then the arm plane
                replace(self.config.path, **{which: tuple(float(v) for v in p)})
                if not self.mode_3d:
                    p = self._into_arm_plane(p)
                path_cfg = replace(self.config.path, **{which: tuple(float(v) for v in p)})
                path_cfg = self._turned(path_cfg, which, wxyz)
                path = PtpPath.from_config(path_cfg)
            except SomikError as exc:
                self.notify("Path", str(exc), error=True)
                with self.lock:
                    self._show_path()  # put the handle back
                return
            if path_cfg == self.config.path:
                if released and self.live_relearn:  # the drag ended where it was: learn fully
                    with self.lock:
                        self._relearn_now()
                    self.panels.show_status()
                elif released:
                    self.panels.show_status()
                return
            self._apply_path(path_cfg, path, t0)
        if self.live_relearn:
            self.relearn_latency_ms = 1000.0 * (time.perf_counter() - t0)
            self.panels.show_status()

    def live_learning(self) -> LearningConfig:
        """The schedule of a live re-learn: while a handle is being dragged, the ``fast`` preset
        (2000 iterations, same lattice and seed) unless the current run is shorter, so that the
        learned path follows the handle (the paper's 2x10^4 iterations take 80-170 ms on this
        2-core machine, the fast preset about a tenth); on release, and for a typed change, the
        current schedule in full, so the path left on screen is the one Learn would give."""
        learning = self.config.learning
        fast = PRESETS["fast"].phases
        if self._dragging and learning.iterations > fast[-1].until:
            return replace(learning, schedule=fast, iterations=fast[-1].until)
        return learning

    def _relearn_now(self) -> None:
        """Learn the live schedule at once, read it out and show it (holds ``lock``). The whole
        schedule is recorded in the timeline; while dragging only its first and last frames
        (the engine's fast path: a frame kept costs about 0.2 ms)."""
        if self._stop_relearn():  # Pause came first: nothing to re-learn
            return
        engine = SomEngine(self.chain, self.path, self.live_learning())
        self.engine = engine
        self.timeline = self._new_timeline(engine, self._stop_relearn)
        if self._dragging:
            self.snapshot = engine.run(should_stop=self._stop_relearn)
            self.timeline.observe(self.snapshot)
        else:
            self.snapshot = self.timeline.run(should_stop=self._stop_relearn)
        if not engine.done:  # paused (or the tab closed): the lattice as it is, read out
            self.status = f"paused at iteration {engine.iteration}"
            if not self.closed:
                self._readout()
                self._show_snapshot()
                self._show_trajectory()
            return
        self._readout()
        self._show_snapshot(streaming=True)  # the arm is not re-posed for every drag event
        self._show_trajectory()
        kind = "fast schedule while dragging" if self._dragging else "whole schedule"
        self.status = f"re-learned live ({kind}): {engine.iteration} iterations"

    def set_learning(self, **changes: Any) -> None:
        """Change the lattice or schedule (fields of LearningConfig); rebuilds the engine."""
        learning = replace(self.config.learning, **changes)  # validates
        if learning == self.config.learning:
            return
        self._pause_learning()
        with self.lock:
            self.config = replace(self.config, learning=learning)
            self._new_engine()
            self.trajectory = None
            self._show_snapshot()
            self._show_trajectory()
            self.status = "lattice changed: press Learn"

    def apply_preset(self, name: str) -> None:
        """Use a named preset (:func:`somik.schedule.apply_preset`: its schedule, run length and
        sample order)."""
        if name not in PRESETS:
            raise ConfigError(f"schedule preset must be one of {', '.join(PRESETS)}; got {name!r}")
        learning = apply_preset(self.config.learning, name)
        fields = dataclasses.fields(learning)
        self.set_learning(**{f.name: getattr(learning, f.name) for f in fields})
        self.panels.sync_learning()

    def set_readout(self, **changes: Any) -> None:
        """Change the readout (fields of ReadoutConfig); re-reads the current lattice."""
        readout = replace(self.config.readout, **changes)
        if readout == self.config.readout:
            return
        with self.lock:
            self.config = replace(self.config, readout=readout)
            if self.trajectory is not None:
                self._readout()
                self._show_trajectory()

    def set_tracking(self, **changes: Any) -> None:
        """Change the tracking experiment (fields of TrackingConfig)."""
        tracking = replace(self.config.tracking, **changes)
        self._check(replace(self.config, tracking=tracking))
        with self.lock:
            changed = tracking != self.config.tracking
            self.config = replace(self.config, tracking=tracking)
            if changed and self.result is not None and not self.tracking_stale:
                self.tracking_stale = True
                self.panels.mark_tracking_stale()

    def set_gain(self, kind: str, joint: int, value: float) -> None:
        """Set ``kp`` or ``kd`` of one joint (N m/rad, N m s/rad)."""
        if kind not in ("kp", "kd"):
            raise ConfigError(f"gain must be kp or kd, got {kind!r}")
        current = getattr(self.config.tracking, kind)
        gains = list(
            getattr(self.gains(), kind) if is_derived(current)
            else per_joint(f"tracking.{kind}", current, self.chain.n_joints)
        )
        gains[joint] = value
        self.set_tracking(**{kind: tuple(float(g) for g in gains)})

    def set_gains_from_arm(self, on: bool) -> None:
        """Leave Kp and Kd to the arm (on), or keep the values they have now as set values."""
        if on:
            self.set_tracking(kp=DERIVED, kd=DERIVED)
        else:
            drive = self.gains()
            self.set_tracking(kp=tuple(map(float, drive.kp)), kd=tuple(map(float, drive.kd)))

    def gains(self) -> Any:
        """The drive (:class:`somik.tracking.Drive`: motors, ``kp``, ``kd`` per joint) the next
        run uses: values left to the arm resolved along the current trajectory (at the arm's
        zero pose, within its limits, before there is one)."""
        with self.lock:
            chain, config, trajectory = self.chain, self.config, self.trajectory
        q = (
            np.asarray(trajectory.q, dtype=float) if trajectory is not None
            else np.clip(np.zeros((1, chain.n_joints)), chain.lower, chain.upper)
        )
        return resolve_drive(chain, q, config.tracking, config.motors)

    def set_mode_3d(self, on: bool) -> None:
        """3D mode: handles move freely; off: the start is projected into the end's arm plane."""
        self.mode_3d = bool(on)
        if not on:
            start = self._into_arm_plane(self.path.p_world_start)
            if np.linalg.norm(start - self.path.p_world_start) > 1e-9:
                self.set_path(start=tuple(float(v) for v in start))
                return
        with self.lock:
            self._show_path()

    def set_live_relearn(self, on: bool) -> None:
        """Re-learn the whole schedule whenever the path changes (at once when turned on)."""
        self.live_relearn = bool(on)
        if on:
            self._pause_learning()
            self.halt.clear()
            self.relearn.submit(("relearn", None, time.perf_counter(), True, None))

    def set_show_wrist(self, on: bool) -> None:
        with self.lock:
            self.show_wrist = bool(on)
            self._show_snapshot()

    def set_shown(self, group: str, on: bool) -> None:
        """Show or hide a group of scene nodes (a Show checkbox); nothing else changes."""
        if group not in self.shown:
            raise ConfigError(f"no scene group {group!r}; groups are {', '.join(self.shown)}")
        with self.lock, self.scene.frame():
            self.scene.set_shown(group, on)

    def set_lesson_pace(self, on: bool) -> None:
        """Stream learning at lesson pace (each schedule phase the same screen time) or at
        Iterations/frame (the fastest run: 1000)."""
        self.lesson_pace = bool(on)
        with self.lock:
            self._plan_pace()

    def set_speed(self, iterations_per_frame: int) -> None:
        """Iterations per learning frame: an integer in [1, 1000]."""
        if (isinstance(iterations_per_frame, bool) or not isinstance(iterations_per_frame, int)
                or not 1 <= iterations_per_frame <= 1000):
            raise ConfigError(
                f"speed must be an integer in [1, 1000] iterations per frame, "
                f"got {iterations_per_frame!r}"
            )
        self.speed = iterations_per_frame

    # -- learning -----------------------------------------------------------------------------

    def _new_timeline(
        self, engine: SomEngine, should_stop: Callable[[], bool] | None = None
    ) -> Timeline:
        return Timeline(engine, self.options.timeline_frames, self.options.timeline_bytes,
                        should_stop)

    def _new_engine(self) -> None:
        """A fresh engine for the current config, at its initial lattice, with a new timeline
        (holds ``lock``). Measuring the first lattice of a 100 x 100 engine takes 0.1-0.35 s
        under load: it asks whether the tab has closed between its parts (closed, the frame
        keeps no measurement; nobody sees it)."""
        self.engine = SomEngine(self.chain, self.path, self.config.learning)
        self.timeline = self._new_timeline(self.engine, lambda: self.closed)
        self.snapshot = self.timeline.frame(0)

    def _readout(self) -> None:
        """Read the current lattice out as a trajectory (holds ``lock``). A readout of a
        large lattice takes up to seconds: it stops when the tab closes (a Pause does not stop
        it, it reads out the paused lattice), the last trajectory kept."""
        try:
            self.trajectory = read_out(self.snapshot, self.chain, self.path, self.config.readout,
                                       should_stop=lambda: self.closed)
        except Stopped:
            return

    def _pause_learning(self) -> None:
        """Stop the learning stream and a replay (never call it holding ``lock``)."""
        self.learner.pause()
        self.replayer.pause()

    def _plan_pace(self) -> None:
        """The lesson-pace plan of the current engine, continued from its iteration (holds
        ``lock``)."""
        engine = self.engine
        if not self.lesson_pace or engine is None:
            self._pace = None
            return
        self._pace = lesson_pace(
            self.engine.schedule.phases, engine.total, self.options.lesson_phase_s,
            self.options.frame_rate_hz,
        )
        self._pace_k = int(np.searchsorted(self._pace, engine.iteration, side="right"))

    def learn(self) -> None:
        """Learn from the initial lattice of the seed; while learning, restart from it; after
        Pause (or Step), continue where the lattice is."""
        restart = self.learner.running
        self._pause_learning()
        with self.lock:
            engine = self.engine
            if restart or engine.done or engine.iteration == 0:
                self._new_engine()
                self.status = "learning"
            else:
                self.status = f"learning (continued from iteration {engine.iteration})"
            self._plan_pace()
            self.trajectory = None
            self._show_snapshot()
            self._show_trajectory()
        self.learner.resume()
        self.panels.show_status()

    def pause(self) -> None:
        """Stop learning where it is (takes effect before the next frame); then the paused
        lattice is drawn and read out (Track can use it). Learn continues, Step goes on one
        iteration at a time. A live re-learn in progress stops too (within one slice of the
        engine, see :meth:`_stop_relearn`), and so does a tracking simulation (within one
        slice of control ticks): its partial run is dropped, the run on screen (if any) stays,
        and Track simulates again from the start (a simulation is not resumed: it is seconds
        at most, and a half-simulated run has no metrics to show)."""
        self.halt.set()
        self.track_halt.set()
        self._pause_learning()
        with self.lock:
            if self.engine is None or not 0 < self.engine.iteration < self.engine.total:
                return
            self.status = f"paused at iteration {self.engine.iteration}"
            self.panels.show_status()  # the effect, at once; the readout follows
            if self.snapshot.iteration != self.engine.iteration:  # frames not drawn since
                self.snapshot = self.engine.snapshot()
            self._show_snapshot()
            self._readout()
            self._show_trajectory()

    def step(self) -> None:
        """One learning iteration (pauses a running learner first)."""
        self._pause_learning()
        with self.lock:
            if self.engine.done:
                self.status = "learning is complete: Reset or Learn to start again"
            else:
                self.snapshot = self.timeline.advance(1)
                self.status = f"stepped to iteration {self.snapshot.iteration}"
                if self.engine.done:
                    self._readout()
                    self._show_trajectory()
            self._show_snapshot()
        self.panels.show_status()

    def reset(self) -> None:
        """Back to the initial lattice of the seed (a new, empty timeline)."""
        self._pause_learning()
        with self.lock:
            self.engine.reset()
            self.timeline = self._new_timeline(self.engine)
            self.snapshot = self.timeline.frame(0)
            self.trajectory = None
            self._show_snapshot()
            self._show_trajectory()
            self.status = "reset to the initial lattice"
        self.panels.show_status()

    def _stop_learning(self) -> bool:
        """Whether a learning frame of the stream stops after the engine's current slice (Pause
        or a closed tab: a frame of 1000 iterations of a 100 x 100 lattice lasts seconds, a
        slice some milliseconds). A frame run while the stream is paused (a test) is not
        stopped by the pause."""
        return self.closed or (self._streaming and not self.learner.running)

    def _stop_relearn(self) -> bool:
        """Whether the live re-learn in progress stops after the engine's current slice."""
        return self.closed or self.halt.is_set()

    def _learn_frame(self) -> bool:
        with self.lock:
            if self.closed or self.engine is None or self.engine.done:
                return False
            self._streaming = self.learner.running
            left = self.engine.total - self.engine.iteration
            if self._pace is not None:
                if self._pace_k >= len(self._pace):
                    n = left
                else:
                    n = int(self._pace[self._pace_k]) - self.engine.iteration
                    self._pace_k += 1
                if n <= 0:
                    return True  # lesson pace: this frame holds the picture
            else:
                n = min(self.speed, left)
            self.timeline.advance(n, should_stop=self._stop_learning, snapshot=False)
            done = self.engine.done
            draw = done or self._may_draw()
            if draw:  # a snapshot only for frames drawn, metrics at most metrics_rate_hz
                measure = done or self.metrics_rate.ready()
                start = time.perf_counter()
                self.snapshot = self.engine.snapshot(metrics=measure,
                                                     should_stop=self._stop_learning)
                if measure:
                    self.metrics_rate.spent(time.perf_counter() - start)
            if done:
                self._readout()
                self.status = f"learned: {self.engine.iteration} iterations"
            if draw:
                self._show_snapshot(streaming=not done)
            if done:
                self._show_trajectory()
            self._check_recording()
        if done:
            self.panels.show_status()
        return not done

    # -- the timeline: scrub and replay ---------------------------------------------------------

    def scrub_learning(self, iteration: float) -> None:
        """Show the recorded lattice in force at ``iteration`` (a number in [0, the run's
        length]): the latest kept snapshot at or before it. Pauses learning; never learns."""
        with self.lock:
            total = self.engine.total if self.engine is not None else 0
        if (isinstance(iteration, bool) or not isinstance(iteration, int | float)
                or not 0 <= iteration <= total):
            raise ConfigError(
                f"learning time must be an iteration in [0, {total}], got {iteration!r}"
            )
        if self.learner.running:
            self.learner.pause()
            with self.lock:
                self._readout()
                self._show_trajectory()
        self.replayer.pause()
        with self.lock:
            if self.timeline is None:
                return
            k = self.timeline.index(iteration)
            self._replay_pos = float(k)
            self._show_frame(k)
        self.panels.show_status()

    def _show_frame(self, k: int) -> None:
        """Draw the timeline's ``k``-th frame and say which it is (holds ``lock``)."""
        timeline = self.timeline
        frame = timeline.frame(k)
        live = self.snapshot.iteration if self.snapshot is not None else 0
        self.status = (
            f"learning time: iteration {frame.iteration} (recorded frame {k + 1} of "
            f"{len(timeline)}; the lattice has learned {live} iterations)"
        )
        self._show_snapshot(snap=frame)
        # the learned path belongs to the live lattice: shown with it only
        current = self.trajectory is not None and frame.iteration >= live
        with self.scene.frame():
            self.scene.show_trajectory(self.trajectory.p_tip if current else None)

    def toggle_replay(self) -> None:
        """Play the recorded timeline from the Learning time on (from the start if at its end),
        or stop the replay. Never learns."""
        if self.replayer.running:
            self.replayer.pause()
            with self.lock:
                self.status = f"replay stopped at iteration {self.shown_iteration}"
            self.panels.show_replaying(False)
            return
        self.learner.pause()
        with self.lock:
            if self.timeline is None or len(self.timeline) < 2:
                raise ConfigError("nothing recorded to replay yet: press Learn first")
            if self.shown_iteration is None or self._replay_pos >= len(self.timeline) - 1:
                self._replay_pos = 0.0
        self._replay_last = time.perf_counter()
        self.status = "replaying the learning run"
        self.panels.show_replaying(True)
        self.replayer.resume()

    def _replay_frame(self) -> bool:
        now = time.perf_counter()
        dt = min(now - self._replay_last, 0.1)
        self._replay_last = now
        with self.lock:
            if self.closed or self.timeline is None:
                return False
            last = len(self.timeline) - 1
            self._replay_pos = min(
                self._replay_pos + dt * self.options.replay_frames_per_s * self.replay_speed,
                float(last),
            )
            self._show_frame(int(self._replay_pos))
            finished = self._replay_pos >= last
            self._check_recording()
        if finished:
            self.status = "replay finished: Replay again, or scrub Learning time"
            self.panels.show_replaying(False)
        return not finished

    def set_replay_speed(self, factor: float) -> None:
        if not 0.25 <= factor <= 4.0:
            raise ConfigError(f"replay speed must be in [0.25, 4], got {factor}")
        self.replay_speed = float(factor)

    def _may_draw(self) -> bool:
        """Whether this learning frame is drawn: a large lattice is drawn less often than every
        frame, so that the stream stays under ``max_stream_bytes_per_s`` (learning itself keeps
        its speed). Holds ``lock``."""
        now = time.perf_counter()
        interval = self.scene.lattice_bytes() / self.options.max_stream_bytes_per_s
        if now - self._drawn_at < interval:
            return False
        self._drawn_at = now
        return True

    # -- tracking -----------------------------------------------------------------------------

    def track(self) -> None:
        """Simulate PD tracking of the learned trajectory (in the background). A simulation
        still running for an earlier press stops at its next slice and this one starts from
        the beginning; Pause stops it (see :meth:`pause`)."""
        self.player.pause()
        self.replayer.pause()
        self._track_asked += 1
        self.track_halt.clear()
        self.status = "tracking: simulating (Pause stops it)"
        self.panels.show_status()
        self.tracker.submit(self._track_asked)

    def _stop_tracking(self, asked: int) -> bool:
        """Whether the simulation of Track press ``asked`` stops after its current slice."""
        return self.closed or self.track_halt.is_set() or asked != self._track_asked

    def _track_job(self, asked: int) -> None:
        with self.lock:
            if self.closed:
                return
            if self.trajectory is None:  # the lattice as it is now
                self._readout()
                self._show_trajectory()
            chain, trajectory, config = self.chain, self.trajectory, self.config
            line = np.stack([self.path.p_world_start, self.path.p_world_end])
        try:
            result = simulate(
                chain, trajectory, config.tracking, config.motors, p_world_line=line,
                should_stop=lambda: self._stop_tracking(asked),
            )
        except Stopped:  # Pause, a later Track or the tab closed: the partial run is dropped
            if not self.closed and asked == self._track_asked:
                self.status = "tracking stopped by Pause: press Track to simulate it again"
                self.panels.show_status()
            return
        except SomikError as exc:
            self.notify("Track", str(exc), error=True)
            return
        with self.lock:
            if self.closed:
                return
            if self.trajectory is not trajectory:  # re-learned or edited while simulating
                self.status = "tracking dropped: the learned path changed meanwhile; press Track"
                self.panels.show_status()
                return
            self.result = result
            self._tracked = trajectory
            self.tracking_stale = False
            self.p_reference = np.asarray(result.p_tip_ref)
            if self.shown_iteration is not None:  # back from a recorded frame to the lattice
                self._show_snapshot()  # the run was tracked from
                self._show_trajectory()
            self.play_t = 0.0
            self.status = "tracked: press Play"
            self.panels.show_tracking(result, self.p_reference)
            self._show_track_frame()
        self.panels.show_status()

    def _frame_index(self) -> int:
        t = np.asarray(self.result.t)
        return int(np.clip(np.searchsorted(t, self.play_t), 0, len(t) - 1))

    def _show_track_frame(self) -> None:
        """Arm, ghost and trail at ``play_t`` (holds ``lock``)."""
        r = self.result
        k = self._frame_index()
        q = np.asarray(r.q[k])
        q_ref = np.asarray(r.q_ref[k])
        with self.scene.frame():
            self.scene.show_arm(q, self._skeleton(q))
            self.scene.show_ghost(q_ref, self._skeleton(q_ref))
            self.scene.show_tracking(self.p_reference, np.asarray(r.p_tip[: k + 1]))
            self.panels.show_time(self.play_t, streaming=self.player.running)

    def toggle_play(self) -> None:
        """Play the tracking run from the timeline position, or pause it."""
        if self.player.running:
            self.player.pause()
            self.status = f"tracking paused at t = {self.play_t:.2f} s"
            self.panels.show_playing(False)
            return
        with self.lock:
            if self.result is None:
                raise ConfigError("nothing to play yet: press Track first")
            if self.play_t >= float(self.result.t[-1]):
                self.play_t = 0.0
        self._play_last = time.perf_counter()
        self.status = "playing the tracking run"
        self.panels.show_playing(True)
        self.player.resume()

    def _play_frame(self) -> bool:
        now = time.perf_counter()
        dt = min(now - self._play_last, 0.1)
        self._play_last = now
        with self.lock:
            if self.closed or self.result is None:
                return False
            end = float(self.result.t[-1])
            self.play_t += dt * self.play_speed
            finished = False
            if self.play_t >= end:
                if self.loop:
                    self.play_t = 0.0
                else:
                    self.play_t = end
                    finished = True
            self._show_track_frame()
            self._check_recording()
        if finished:
            self.status = "tracking played: Play again, or scrub the timeline"
            self.panels.show_playing(False)
        return not finished

    def scrub(self, t: float) -> None:
        """Show the tracking run at time ``t`` (s), a number in [0, end of the run]."""
        with self.lock:
            end_s = float(self.result.t[-1]) if self.result is not None else math.inf
            if isinstance(t, bool) or not isinstance(t, int | float) or not 0.0 <= t <= end_s:
                raise ConfigError(f"time must be a number of seconds in [0, {end_s:g}], got {t!r}")
            if self.result is None:
                return
            t = float(t)
            if abs(t - self.play_t) < 1e-9:
                return
            self.play_t = t
            self._play_last = time.perf_counter()
            if not self.player.running:
                self.status = f"tracking run at t = {t:.2f} s"
            self._show_track_frame()
        self.panels.show_status()

    def set_play_speed(self, factor: float) -> None:
        if not 0.25 <= factor <= 4.0:
            raise ConfigError(f"playback speed must be in [0.25, 4], got {factor}")
        self.play_speed = float(factor)

    def set_loop(self, on: bool) -> None:
        self.loop = bool(on)

    # -- export -------------------------------------------------------------------------------

    def _send(self, filename: str, text: str) -> None:
        """Send ``text`` to this tab as a file download."""
        self.client.send_file_download(filename, text.encode("utf-8"), save_immediately=True)

    def download_trajectory(self) -> None:
        with self.lock:
            if self.trajectory is None:
                raise ConfigError("no learned trajectory yet: press Learn (or Pause) first")
            text = self.trajectory.csv_text()
        self._send("traj.csv", text)

    def download_tracking(self) -> None:
        with self.lock:
            if self.result is None:
                raise ConfigError("no tracking run yet: press Track first")
            text = self.result.csv_text()
        self._send("track.csv", text)

    def shown_config(self) -> SomikConfig:
        """The configuration as a tab sees it: the server's URDF by file name, not its path."""
        robot = self.config.robot
        return replace(self.config, robot=replace(robot, urdf=Path(robot.urdf).name)) if (
            robot.urdf) else self.config

    def download_config(self) -> None:
        with self.lock:
            text = dumps_config(self.shown_config())
        self._send("somik.toml", text)

    def load_config(self, name: str, content: bytes) -> None:
        """Load an uploaded TOML config (parsed in memory, at most MAX_CONFIG_BYTES). The arm is
        the server's: an uploaded ``[robot]`` section is ignored (and said so)."""
        if len(content) > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"config {name!r} is {len(content)} bytes; at most {MAX_CONFIG_BYTES} are read"
            )
        try:
            text = content.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(f"config {name!r} is not UTF-8 text") from None
        uploaded = loads_config(text)
        config = self._check(replace(uploaded, robot=self.config.robot))
        ignored = uploaded.robot not in (self.config.robot, self.shown_config().robot)
        PtpPath.from_config(config.path)
        self._pause_learning()
        self.player.pause()
        with self.lock:
            self.config = config
            self.path = PtpPath.from_config(config.path)
            self.trajectory = None
            self._new_engine()
            self._show_snapshot()
            self._show_trajectory()
            self.status = f"loaded {name}"
        self.panels.sync_all()
        self.panels.show_status()
        if ignored:
            self.notify("Config", "its [robot] section was ignored: the arm is set by the server")

    def toggle_record(self) -> None:
        """Start recording the 3D scene, or stop and download it as a self-contained HTML
        replay (viser's client with the recording embedded)."""
        self._pause_learning()
        self.player.pause()
        with self.lock:
            if self.recorder is None:
                self.recorder = Recorder(
                    self.client, self.options.max_recording_s, self.options.max_recording_bytes
                )
                self.scene.remove()  # re-create every node so the recording holds the scene
                self.scene = self._build_scene()
                self.scene.recorder = self.recorder
                self._show_path()
                self._show_snapshot()
                self._show_trajectory()
                if self.result is not None:
                    self._show_track_frame()
                recording = True
            else:
                html = self.recorder.html()
                self.recorder = None
                self.scene.recorder = None
                recording = False
        self.panels.show_recording(recording)
        if not recording:
            self._send("somik-replay.html", html)

    def _check_recording(self) -> None:
        """Stop a recording that reached its length or size limit and send it (holds ``lock``)."""
        if self.recorder is None or not self.recorder.full:
            return
        r = self.recorder
        html = r.html()
        self.recorder = None
        self.scene.recorder = None
        self.panels.show_recording(False)
        self._send("somik-replay.html", html)
        self.notify(
            "Recording",
            f"stopped at its limit ({r.duration_s:.0f} s of at most {r.max_duration_s:.0f} s, "
            f"{r.nbytes / 1e6:.0f} MB of at most {r.max_bytes / 1e6:.0f} MB) and downloaded",
        )

    # -- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """The tab closed: stop every thread and drop the arrays."""
        self.closed = True
        self.panels.tune.close()
        for worker in (
            self.gui_queue, self.learner, self.player, self.replayer, self.relearn, self.tracker,
        ):
            worker.close()
        for loop in (self.learner, self.player, self.replayer):
            self.budget.remove(loop)
        with self.lock:
            self.engine = self.snapshot = self.trajectory = self.result = None
            self.p_reference = None
            self.recorder = None
            self.timeline = None
