"""One browser tab: its experiment, 3D scene, GUI and streams.

A :class:`Session` is created for every client that connects and closed when it disconnects. It
owns a headless :class:`~somik.experiment.Experiment` (the state and its rules), the scene
(:mod:`somik.app.scene`), the tabs (:mod:`somik.app.tabs`) and the streams
(:mod:`somik.app.streams`). Widgets run experiment commands through :meth:`Session.do`; every
change, from a widget or a stream, is shown by :meth:`Session.report`: the scene first, the tabs
next, the status line last, in one atomic update of the tab.

Threads and locks:

- A tab's GUI events run one at a time, in the order the tab sent them, on the session's
  ``gui_queue`` thread (viser alone would run them concurrently on its thread pool, so a stale
  value or click could land after a newer one). A value set on the server (the session showing
  its state, a test driving a widget) runs its callback at once on the setting thread. Each
  holds ``gui_lock`` (re-entrant: a callback that restores a widget's last valid value fires that
  widget's callback again on the same thread) while it changes the session.
- The streams run on the session's own threads and take ``lock`` (the state lock) for each
  frame. Lock order: ``gui_lock`` before ``lock``.
"""

from __future__ import annotations

import contextlib
import math
import re
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import viser

from somik.config import dumps_config
from somik.errors import ConfigError, one_line
from somik.experiment import Changed, Experiment
from somik.som import Snapshot
from somik.status import Activity, status_line

from .budget import FrameBudget
from .options import StreamOptions
from .presentation import Framing, facing_azimuth, framed_points
from .recording import Recorder
from .scene import SessionScene
from .shared import SharedArm
from .streams import Streams
from .tabs import Tabs
from .view import ARM_WHILE_LEARNING, Shown, ViewState
from .viser_bridge import websocket_path
from .widgets import Binder
from .worker import SerialQueue


def without_folders(text: str) -> str:
    """``text`` with every absolute path cut to its last part (``/srv/arms/ur5/ur5.urdf`` ->
    ``ur5.urdf``): a tab is told which of the server's files a message is about, not where the
    server keeps them."""
    return re.sub(r"(?<![\w.~])/(?:[^/\s'\"]+/)+", "", text)


def asks_presentation(client: viser.ClientHandle) -> bool:
    """Whether the tab asked for presentation mode in its address: the page opened as
    ``http://HOST:PORT/?websocket=ws://HOST:PORT/present`` (viser's client connects to the
    ``websocket`` parameter's address, and it drops the page's own query string from it, so
    ``/present`` is the one part of the page's URL the server sees)."""
    return websocket_path(client).rstrip("/").endswith("/present")


class Companion(Protocol):
    """A second run drawn beside this tab's (:class:`somik.app.compare_view.CompareView`)."""

    def draw_lattice(self) -> None: ...
    def draw_track(self) -> None: ...
    def rebuild(self) -> None: ...


class Session:
    """One browser tab.

    Args:
        client: The tab's viser client handle.
        arm: What the server's sessions share.
        options: How to stream (default :class:`StreamOptions`).
        budget: The server's frame budget (default: one of this tab's own).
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
        self.gui_lock = threading.RLock()
        self.lock = threading.RLock()
        self.closed = False
        self.view = ViewState()
        self.recorder: Recorder | None = None
        self.companion: Companion | None = None
        """The second run of a comparison, drawn wherever this tab's run is (Compare tab)."""
        self._arm_posed_at = 0.0
        self.framing = Framing(client, self.options.presentation_fill,
                               self.options.presentation_panel_px)
        """Presentation mode's camera."""
        self._arm_q: np.ndarray | None = None
        """The joint angles the arm is drawn at, rad (None before it is drawn)."""
        self._drawn: tuple[int, np.ndarray] | None = None
        """The live lattice drawn last: its iteration and tool tips (its neurons' moves start
        there); None after a recorded one."""
        self.exp = Experiment(
            arm.setup, timeline_frames=self.options.timeline_frames,
            timeline_bytes=self.options.timeline_bytes, cancelled=lambda: self.closed,
        )
        cid = client.client_id
        self.name = str(cid)
        """Tells this tab's threads apart from other tabs' (its client id)."""
        self.gui_queue = SerialQueue(f"somik-gui-{cid}", self.report_error)
        """The tab's GUI events, in arrival order (see :meth:`Binder.on_event`)."""
        self.scene = self._build_scene()
        self.streams = Streams(self, self.name, self.budget)
        binder = Binder(self.gui_queue.submit, self.gui_lock,
                        lambda *args, **kwargs: self.notify(*args, **kwargs))
        self.tabs = Tabs(client.gui, binder, self)
        with self.lock:
            self.report(Changed.EVERYTHING & ~Changed.SETTINGS)
        client.camera.on_update(self._camera_reported)
        if asks_presentation(client):
            self.set_presenting(True)
        for message in arm.warnings:
            self.notify("URDF", message, error=True)

    # -- what the tabs and streams ask ----------------------------------------------------------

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

    def report_error(self, exc: BaseException) -> None:
        """An unexpected error of a thread: a notification naming it."""
        self.notify("Error", f"{type(exc).__name__}: {exc}", error=True)

    def sent(self) -> bool:
        """Whether the tab has received the last frame (a stream's next frame waits for it)."""
        return self.scene.sent()

    def lattice_bytes(self) -> int:
        """Bytes of one lattice frame as the scene sends it."""
        return self.scene.lattice_bytes()

    def shown_snapshot(self) -> Snapshot | None:
        """The lattice on screen: a recorded frame being scrubbed or replayed, else the live
        one."""
        exp = self.exp
        if self.view.shown_iteration is None or exp.timeline is None:
            return exp.snapshot
        return exp.timeline.frame(exp.timeline.index(self.view.shown_iteration))

    def do(self, command: Callable[[Experiment], Changed], *,
           keeps_lattice: bool = False) -> None:
        """Run an experiment command and show what it changed. Learning and a replay stop
        first unless the command ``keeps_lattice`` (a readout, a tracking setting); under Live
        re-learn a changed path is re-learned next."""
        if not keeps_lattice:
            self.streams.pause_learning()
        with self.lock:
            changed = command(self.exp)
            if changed & Changed.LATTICE:
                self.view.shown_iteration = None
            self.report(changed)
        if self.exp.live_relearn and changed & Changed.PATH and not changed & Changed.LATTICE:
            self.streams.relearn_later()

    # -- showing --------------------------------------------------------------------------------

    def report(self, changed: Changed, shown: Shown = Shown.NOTHING,
               streaming: bool = False) -> None:
        """Show what ``changed`` (in the experiment) and ``shown`` (in the view) name, in one
        atomic update of the tab: the scene, then the tabs, then the status line (holds
        ``lock``)."""
        if self.closed:
            return
        exp, scene = self.exp, self.scene
        if changed & Changed.TRACKING:
            self.streams.player.pause(wait=False)
            self.view.play_t, self.view.playing = 0.0, False
            shown |= Shown.PLAY_TIME | Shown.PLAYING
        with scene.frame():
            if changed & Changed.TRACKING and exp.result is None:
                scene.show_ghost(None, None)
                scene.show_tracking(None, None)
            if changed & Changed.LATTICE or shown & Shown.FRAME:
                self._draw_lattice(streaming)
            if changed & Changed.TRAJECTORY or shown & Shown.FRAME:
                live = exp.snapshot.iteration if exp.snapshot is not None else 0
                current = exp.trajectory is not None and (
                    self.view.shown_iteration is None or self.view.shown_iteration >= live)
                scene.show_trajectory(exp.trajectory.p_tip if current else None)
            if changed & (Changed.PATH | Changed.ARM) or shown & Shown.HANDLES:
                self._draw_path()
            if shown & Shown.PLAY_TIME and exp.result is not None:
                self._draw_track_frame()
            if (changed & Changed.TRAJECTORY and self.view.presenting
                    and exp.trajectory is not None and not exp.live_relearn):
                self.frame_arm_and_path()  # a learned path: framed with the arm as drawn
            self.tabs.show(changed, shown, streaming, status=self.status_text())
        for title, body in exp.notes:
            self.notify(title, body)
        exp.notes.clear()

    def status_text(self) -> str:
        """The status line as the tab shows it (holds ``lock``)."""
        return status_line(self.exp, self.activity())

    def activity(self) -> Activity:
        """What this tab's view and streams are doing (for the status line)."""
        view, streams, recorder = self.view, self.streams, self.recorder
        tune = self.tabs.learning.tune
        return Activity(
            learning=streams.learning, simulating=streams.simulating,
            playing=view.playing, play_t=view.play_t, replaying=view.replaying,
            shown_iteration=view.shown_iteration,
            recording_s=None if recorder is None else recorder.duration_s,
            tuning=tune.progress_text(),
        )

    def _skeleton(self, q: np.ndarray) -> np.ndarray:
        """Joint origins of the arm at ``q (n,)``: root, each joint frame, tool: (n+2, 3)."""
        frames = self.exp.chain.fk(np.asarray(q, dtype=float))
        return np.concatenate([np.zeros((1, 3)), frames[:, :3, 3]])

    def _draw_path(self) -> None:
        """Path line, handles, axis arrows, unreachable marks and workspace."""
        exp = self.exp
        path = exp.path
        ends = exp.path_orientation()
        # the arrows: the tool's z axis where the model learns its orientation, else phi's
        axes = ((ends[0][:, 2], ends[1][:, 2]) if ends is not None else
                (exp.axis_direction(path.phi_start), exp.axis_direction(path.phi_end)))
        self.scene.fit_path(path.length)
        self.scene.show_path(path.p_world_start, path.p_world_end, *axes, exp.path_unreachable())
        self.scene.set_handle_mode(not self.view.mode_3d and exp.has_arm_plane(), exp.azimuth())
        self.scene.set_handle_rotation(ends)
        self.scene.show_workspace(exp.outline_world())

    def _draw_lattice(self, streaming: bool) -> None:
        """The lattice on screen with its best-matching unit and neighbourhood, and the arm at
        that unit; while ``streaming``, the arm is posed at most ``arm_rate_hz`` times a second
        (posing the URDF costs more than the lattice), and never while a tracking run plays."""
        snap = self.shown_snapshot()
        if snap is None:
            return
        bmu = snap.bmu
        has_step = snap.iteration > 0 and bmu is not None
        now = time.perf_counter()
        pose_arm = not (self.exp.result is not None and self.streams.player.running) and (
            not streaming or now - self._arm_posed_at
            >= 1.0 / (self.options.arm_rate_hz * self.budget.extras_scale()))
        self.scene.show_lattice(
            snap.p_tip, snap.p_wrist, tuple(bmu) if has_step else None,
            snap.neighbourhood if has_step else None, self.view.show_wrist,
            snap.p_world_target if has_step else None,
        )
        self._draw_moves(snap)
        if pose_arm and self.view.arm_while_learning == "hidden":
            self.scene.show_arm(None, None)
        elif pose_arm:
            self._arm_posed_at = now
            q = snap.q[bmu[0], bmu[1]] if has_step else snap.q.reshape(-1, snap.q.shape[-1])[0]
            self._arm_q = q
            self.scene.show_arm(q, self._skeleton(q))
        if self.companion is not None:
            self.companion.draw_lattice()

    def _draw_moves(self, snap: Snapshot) -> None:
        """The neurons' moves from the live lattice drawn last to ``snap`` as it learns (one
        learning step each frame early in a lesson-paced run, and under Slow steps); none for
        a recorded lattice, after one, or after a jump back or to another lattice."""
        live = self.view.shown_iteration is None
        drawn, self._drawn = self._drawn, (snap.iteration, snap.p_tip) if live else None
        if live and drawn is not None and drawn[0] == snap.iteration:
            self._drawn = drawn  # the same lattice drawn again: its moves stay
            return
        p_to = snap.p_tip.reshape(-1, 3)
        if drawn is None or drawn[0] >= snap.iteration or drawn[1].shape != snap.p_tip.shape:
            self.scene.show_moves(None, None)
            return
        p_from = drawn[1].reshape(-1, 3)
        moved = np.linalg.norm(p_to - p_from, axis=1) > 1e-6
        self.scene.show_moves(p_from[moved], p_to[moved])

    def _draw_track_frame(self) -> None:
        """Arm, ghost and trail at the playback time."""
        r = self.exp.result
        t = np.asarray(r.t)
        k = int(np.clip(np.searchsorted(t, self.view.play_t), 0, len(t) - 1))
        q, q_ref = np.asarray(r.q[k]), np.asarray(r.q_ref[k])
        self._arm_q = q
        self.scene.show_arm(q, self._skeleton(q))
        self.scene.show_ghost(q_ref, self._skeleton(q_ref))
        self.scene.show_tracking(np.asarray(r.p_tip_ref), np.asarray(r.p_tip[: k + 1]))
        if self.companion is not None:
            self.companion.draw_track()

    def _build_scene(self) -> SessionScene:
        options = self.options
        scene = SessionScene(
            self.client, self.arm.drawing, self.exp.chain.joint_names, self.view.shown,
            options.max_stream_bytes_per_s / options.frame_rate_hz, self.arm.setup.scale,
            self.exp.path.length,
        )

        def on_drag(which: str):
            async def callback(event: viser.TransformControlsEvent) -> None:
                position = np.array(event.target.position, dtype=float)
                wxyz = np.array(event.target.wxyz, dtype=float)
                self.streams.drag(which, position, released=event.phase == "end", wxyz=wxyz)

            return callback

        scene.start_handle.on_update(on_drag("start"))
        scene.end_handle.on_update(on_drag("end"))
        if self.companion is not None:  # a rebuilt scene (a recording): the second run's too
            self.companion.rebuild()
        return scene

    def scene_frame(self) -> contextlib.AbstractContextManager[None]:
        """One atomic update of the 3D view (:meth:`SessionScene.frame`)."""
        return self.scene.frame()

    # -- controls (the buttons and view settings) -----------------------------------------------

    def learn(self) -> None:
        self.streams.learn()

    def pause(self) -> None:
        self.streams.pause()

    def step(self) -> None:
        self.streams.step()

    def reset(self) -> None:
        self.streams.reset()

    def scrub_learning(self, iteration: float) -> None:
        self.streams.scrub_learning(iteration)

    def toggle_replay(self) -> None:
        self.streams.toggle_replay()

    def track(self) -> None:
        self.streams.track()

    def toggle_play(self) -> None:
        self.streams.toggle_play()

    def scrub(self, t: float) -> None:
        self.streams.scrub(t)

    def set_replay_speed(self, factor: float) -> None:
        if not 0.25 <= factor <= 4.0:
            raise ConfigError(f"replay speed must be in [0.25, 4], got {factor}")
        self.view.replay_speed = float(factor)

    def set_play_speed(self, factor: float) -> None:
        if not 0.25 <= factor <= 4.0:
            raise ConfigError(f"playback speed must be in [0.25, 4], got {factor}")
        self.view.play_speed = float(factor)

    def set_loop(self, on: bool) -> None:
        self.view.loop = bool(on)

    def set_lesson_pace(self, on: bool) -> None:
        """Stream learning at lesson pace (each schedule phase the same screen time) or at
        Iterations per frame."""
        self.view.lesson_pace = bool(on)
        with self.lock:
            self.streams.plan_pace()

    def set_slow_steps(self, on: bool) -> None:
        """Stream learning one iteration at a time, each ``slow_step_s`` on screen (else at
        lesson pace or Iterations per frame)."""
        with self.lock:
            self.view.slow_steps = bool(on)
            self.streams.plan_pace()

    def set_speed(self, iterations_per_frame: int) -> None:
        """Iterations per learning frame: an integer in [1, 1000]."""
        if (isinstance(iterations_per_frame, bool) or not isinstance(iterations_per_frame, int)
                or not 1 <= iterations_per_frame <= 1000):
            raise ConfigError(
                f"speed must be an integer in [1, 1000] iterations per frame, "
                f"got {iterations_per_frame!r}"
            )
        self.view.speed = iterations_per_frame

    def set_mode_3d(self, on: bool) -> None:
        """3D mode: handles move freely; off: the start is projected into the end's arm plane."""
        self.view.mode_3d = bool(on)
        exp = self.exp
        if not on:
            start = exp.into_arm_plane(exp.path.p_world_start)
            if np.linalg.norm(start - exp.path.p_world_start) > 1e-9:
                self.do(lambda e: e.set_path(start=tuple(float(v) for v in start)))
                return
        with self.lock:
            self.report(Changed.NOTHING, Shown.HANDLES)

    def set_live_relearn(self, on: bool) -> None:
        """Re-learn the whole schedule whenever the path changes (at once when turned on)."""
        with self.lock:
            self.exp.live_relearn = bool(on)
        if on:
            self.streams.pause_learning()
            self.streams.relearn_later()

    def set_show_wrist(self, on: bool) -> None:
        with self.lock:
            self.view.show_wrist = bool(on)
            self.report(Changed.LATTICE)

    def set_presenting(self, on: bool) -> None:
        """Presentation mode: on, a head-on camera on the arm plane framing the arm and the
        path (``presentation_fill`` of the view's height), larger text and a wider panel
        (larger plots); off, the panel as it was (the camera stays where it is)."""
        with self.lock:
            self.view.presenting = bool(on)
            self.tabs.top.show_presenting(self.view.presenting)
            if on:
                self.frame_arm_and_path()

    def _camera_reported(self, camera: viser.CameraHandle) -> None:
        """The tab reported its camera (moved, or its view resized): in presentation mode, a
        view of another size is framed again (the tab's own moves are left alone)."""
        if self.closed or not self.view.presenting:
            return
        if self.framing.resized(camera):
            with self.lock:
                self.frame_arm_and_path()

    def frame_arm_and_path(self) -> None:
        """Point the camera at the arm plane head-on, the arm (as drawn, and at the learned
        path's ends) and the path filling ``presentation_fill`` of the view's height in the
        part the GUI panel leaves (:class:`~somik.app.presentation.Framing`). Presentation
        mode frames when it is turned on, when the view changes size, and when a learned path
        appears (not while re-learning live, so a dragged handle does not move the view)."""
        exp = self.exp
        poses = [q for q in (self._arm_q,) if q is not None]
        if exp.trajectory is not None:
            poses += [exp.trajectory.q[0], exp.trajectory.q[-1]]
        self.framing.frame(framed_points(exp, self.scene, poses, self._skeleton),
                           facing_azimuth(exp))

    def set_arm_while_learning(self, choice: str) -> None:
        """What the arm shows while the lattice is on screen (a key of
        :data:`~somik.app.view.ARM_WHILE_LEARNING`)."""
        if choice not in ARM_WHILE_LEARNING:
            raise ConfigError(f"the arm while learning is one of "
                              f"{', '.join(ARM_WHILE_LEARNING)}; got {choice!r}")
        with self.lock:
            self.view.arm_while_learning = choice
            self.report(Changed.LATTICE)

    def set_shown(self, group: str, on: bool) -> None:
        """Show or hide a group of scene nodes (a Show checkbox); nothing else changes."""
        if group not in self.view.shown:
            raise ConfigError(
                f"no scene group {group!r}; groups are {', '.join(self.view.shown)}")
        with self.lock, self.scene.frame():
            self.scene.set_shown(group, on)

    # -- export ---------------------------------------------------------------------------------

    def _send(self, filename: str, text: str) -> None:
        """Send ``text`` to this tab as a file download."""
        self.client.send_file_download(filename, text.encode("utf-8"), save_immediately=True)

    def download_trajectory(self) -> None:
        with self.lock:
            if self.exp.trajectory is None:
                raise ConfigError("no learned trajectory yet: press Learn (or Pause) first")
            text = self.exp.trajectory.csv_text()
        self._send("traj.csv", text)

    def download_tracking(self) -> None:
        with self.lock:
            if self.exp.result is None:
                raise ConfigError("no tracking run yet: press Track first")
            text = self.exp.result.csv_text()
        self._send("track.csv", text)

    def download_config(self) -> None:
        with self.lock:
            text = dumps_config(self.exp.shown_config())
        self._send("somik.toml", text)

    def load_config(self, name: str, content: bytes) -> None:
        """Load an uploaded TOML config (the arm stays the server's)."""
        self.streams.player.pause()
        self.do(lambda e: e.load_config(name, content))

    def toggle_record(self) -> None:
        """Start recording the 3D scene, or stop and download it as a self-contained HTML
        replay (viser's client with the recording embedded)."""
        self.streams.pause_learning()
        self.streams.player.pause()
        html = None
        with self.lock:
            if self.recorder is None:
                self.recorder = Recorder(
                    self.client, self.options.max_recording_s, self.options.max_recording_bytes
                )
                self.scene.remove()  # re-create every node so the recording holds the scene
                self.scene = self._build_scene()
                self.scene.recorder = self.recorder
                self.view.recording = True
                self.report(Changed.LATTICE | Changed.TRAJECTORY | Changed.PATH,
                            Shown.RECORDING | Shown.PLAY_TIME)
            else:
                html = self.recorder.html()
                self._stop_recording()
        if html is not None:
            self._send("somik-replay.html", html)

    def save_replay(self) -> None:
        """Download the learning run as recorded (every frame of its timeline, at Replay's 1x)
        and the tracking run on screen (at its own speed) as a self-contained HTML replay,
        without having recorded: the scene is drawn frame by frame into a recording made for
        it (the tab shows them pass), then as it was."""
        self.streams.pause_learning()
        self.streams.player.pause()
        options = self.options
        with self.lock:
            exp, view = self.exp, self.view
            timeline = exp.timeline
            if timeline is None or len(timeline) < 2:
                raise ConfigError("nothing learned to save yet: press Learn first")
            if self.recorder is not None:
                raise ConfigError("a recording is running: press Stop recording first")
            step = 1.0 / options.replay_frames_per_s
            recorder = Recorder(self.client, math.inf, options.max_recording_bytes, step)
            kept = view.shown_iteration, view.play_t
            self.scene.remove()  # re-create every node so the replay holds the scene
            self.scene = self._build_scene()
            self.scene.recorder = recorder
            with self.scene.frame():
                self._draw_path()
            for k in range(len(timeline)):
                view.shown_iteration = timeline.frame(k).iteration
                with self.scene.frame():
                    self._draw_lattice(False)
                if recorder.full:
                    break
            if exp.trajectory is not None:
                with self.scene.frame():
                    self.scene.show_trajectory(exp.trajectory.p_tip)
            if exp.result is not None:
                for t in np.arange(0.0, float(exp.result.t[-1]) + step, step):
                    view.play_t = float(t)
                    with self.scene.frame():
                        self._draw_track_frame()
            html = recorder.html()
            self.scene.recorder = None
            view.shown_iteration, view.play_t = kept
            self.report(Changed.LATTICE | Changed.TRAJECTORY | Changed.PATH,
                        Shown.FRAME | Shown.PLAY_TIME)
        self._send("somik-replay.html", html)

    def _stop_recording(self) -> None:
        self.recorder = None
        self.scene.recorder = None
        self.view.recording = False
        self.report(Changed.NOTHING, Shown.RECORDING)

    def check_recording(self) -> None:
        """Stop a recording that reached its length or size limit and send it (holds ``lock``)."""
        if self.recorder is None or not self.recorder.full:
            return
        r = self.recorder
        html = r.html()
        self._stop_recording()
        self._send("somik-replay.html", html)
        self.notify(
            "Recording",
            f"stopped at its limit ({r.duration_s:.0f} s of at most {r.max_duration_s:.0f} s, "
            f"{r.nbytes / 1e6:.0f} MB of at most {r.max_bytes / 1e6:.0f} MB) and downloaded",
        )

    # -- lifetime -------------------------------------------------------------------------------

    def close(self) -> None:
        """The tab closed: stop every thread and drop the arrays."""
        self.closed = True
        self.companion = None
        self.tabs.close()
        self.gui_queue.close()
        self.streams.close()
        with self.lock:
            self.recorder = None
            self.exp.close()

