"""The browser app without a browser: a real viser server on port 0, a real websocket client per
session (:class:`somik.app.probe.Probe`), and the session driven through its widgets' handles
(setting ``handle.value`` fires the widget's callbacks; a button's ``value = True`` presses it)."""

from __future__ import annotations

import base64
import dataclasses
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import msgspec
import numpy as np
import pytest
import zstandard

from somik import metrics
from somik.app import App, Session, StreamOptions
from somik.app.address import announce, is_loopback, shown_url
from somik.app.probe import Probe, wait_until
from somik.app.scene import lattice_edges
from somik.config import PAPER_DRIVE, SomikConfig, dumps_config, loads_config, per_joint
from somik.schedule import PRESETS
from somik.som import SomEngine

SHORT = 300
"""Iterations of the short learning runs of these tests."""


def wait(predicate: Callable[[], bool], timeout: float = 30.0) -> bool:
    """Whether ``predicate`` came true within ``timeout`` s (generous: a loaded machine is slow,
    and a true predicate returns at once)."""
    return wait_until(predicate, timeout)


def press(button) -> None:
    button.value = True  # fires the click callbacks synchronously


class Tab:
    """One connected tab: the websocket client and the server's session for it. Unless
    ``lesson``, Lesson pace is unticked (the tests stream at Iterations per frame)."""

    def __init__(self, app: App, lesson: bool = False) -> None:
        before = set(app.sessions)
        self.probe = Probe(f"ws://127.0.0.1:{app.port}")
        assert wait(lambda: set(app.sessions) - before, 30.0)  # after the kernels warm up
        self.session: Session = app.sessions[max(set(app.sessions) - before)]
        self.probe.uuid("Learn", 30.0)  # the session's widgets arrive once it is built
        if not lesson:
            self.session.tabs.learning.lesson.value = False
        self.notes: list[tuple[str, str]] = []
        self.downloads: dict[str, bytes] = {}
        notify = self.session.notify

        def record_notify(title: str, body: str, error: bool = False) -> None:
            self.notes.append((title, body))
            notify(title, body, error)

        def record_download(name: str, content: bytes, *args, **kwargs) -> None:
            self.downloads[name] = content

        self.session.notify = record_notify  # type: ignore[method-assign]
        self.session.client.send_file_download = record_download  # type: ignore[method-assign]

    @property
    def panels(self):
        return self.session.tabs

    def close(self, app: App) -> None:
        cid = self.session.client.client_id
        self.probe.close()
        assert wait(lambda: cid not in app.sessions)


@pytest.fixture
def tab(app: App) -> Iterator[Tab]:
    t = Tab(app)
    yield t
    t.close(app)


def short_learning(t: Tab) -> None:
    """Learn SHORT iterations to the end (fast: 1000 iterations a frame)."""
    t.panels.learning.iterations.value = SHORT
    t.panels.learning.speed.value = 1000
    press(t.panels.learning.learn)
    assert wait(lambda: t.session.exp.engine.done and not t.session.streams.learner.running)
    assert t.session.exp.trajectory is not None


# -- layout ---------------------------------------------------------------------------------------


def test_tabs_and_buttons_have_the_names_of_the_issue(tab: Tab) -> None:
    assert tab.panels.group._tab_labels == ("Path", "Learning", "Tracking", "Export", "Compare")
    labels = {w["props"]["label"] for w in tab.probe.widgets.values()}
    for label in ("Learn", "Pause", "Step", "Reset", "Track", "Play"):
        assert label in labels
    assert wait(lambda: tab.probe.count("/som/tips") >= 1)  # the initial lattice is shown at once
    assert tab.probe.count("/arm") >= 1


def test_initial_scene_is_the_papers_scenario(tab: Tab) -> None:
    s = tab.session
    scene = s.scene
    np.testing.assert_allclose(scene.start_handle.position, (0.0, 0.0, 1.0))
    np.testing.assert_allclose(scene.end_handle.position, (0.485, 0.0, 0.321))
    assert scene.tips.points.dtype == np.float32
    assert scene.tips.points.shape == (100, 3)
    np.testing.assert_allclose(scene.tips.points, s.exp.snapshot.p_tip.reshape(-1, 3), atol=1e-6)
    assert scene.edges.points.shape == (180, 2, 3)  # 10x9 + 9x10 grid edges
    # the paper's start point is 0.03 m out of reach: marked, and said so
    assert scene.unreachable.visible
    assert "out of reach" in tab.panels.path.path_info.content
    assert scene.workspace.visible
    # the paper's arm takes the principal axis phi, not the tool's roll, pitch, yaw
    assert s.exp.path_model().orientation_inputs == ("phi_start_deg", "phi_end_deg")
    assert tab.panels.path.phi_start.visible and tab.panels.path.phi_end.visible
    assert not tab.panels.path.rpy_start.visible and not tab.panels.path.rpy_end.visible


# -- learning -------------------------------------------------------------------------------------


def test_learn_streams_frames_and_pause_stops_within_a_frame(tab: Tab) -> None:
    s = tab.session
    tab.panels.learning.speed.value = 5
    t0 = time.perf_counter()
    press(tab.panels.learning.learn)
    assert wait(lambda: tab.probe.count("/som/tips", t0) >= 10)
    assert s.streams.learner.running
    first = tab.probe.first_after("/som/tips", t0)
    assert first is not None
    press(tab.panels.learning.pause)
    assert not s.streams.learner.running
    frozen = s.exp.engine.iteration
    assert 0 < frozen < s.exp.engine.total
    time.sleep(0.1)
    assert s.exp.engine.iteration == frozen
    assert s.status_text().startswith(f"paused at iteration {frozen} of")
    # Pause takes effect inside the frame in flight, at the engine's next slice (a frame of a
    # large lattice lasts seconds), so the lattice need not stop on a frame boundary
    assert s.exp.trajectory is not None  # a paused lattice is read out (Track can use it)
    engine = s.exp.engine
    press(tab.panels.learning.learn)  # after Pause, Learn continues where the lattice is
    assert wait(lambda: s.exp.engine.iteration > frozen)
    assert s.exp.engine is engine
    press(tab.panels.learning.pause)


def test_step_is_one_iteration_and_highlights_the_bmu(tab: Tab) -> None:
    s = tab.session
    press(tab.panels.learning.step)
    assert s.exp.engine.iteration == 1
    snap = s.exp.snapshot
    i, j = snap.bmu
    assert tab.session.scene.bmu.visible
    np.testing.assert_allclose(s.scene.bmu.points[0], snap.p_tip[i, j], atol=1e-6)
    assert s.scene.target.visible  # the path point the units competed for
    np.testing.assert_allclose(s.scene.target.points[0], snap.p_world_target, atol=1e-6)
    moved = snap.neighbourhood.reshape(-1)
    assert moved[i * snap.cols + j]
    # the neighbourhood: the lattice edges whose both neurons moved
    edges = lattice_edges(snap.rows, snap.cols)
    inside = edges[moved[edges].all(axis=1)]
    assert len(inside) > 0
    np.testing.assert_allclose(
        s.scene.neighbourhood.points, snap.p_tip.reshape(-1, 3)[inside], atol=1e-6
    )
    press(tab.panels.learning.step)
    assert s.exp.engine.iteration == 2


def test_reset_returns_to_the_seeds_initial_lattice(tab: Tab) -> None:
    s = tab.session
    initial = s.exp.snapshot.p_tip.copy()
    tab.panels.learning.speed.value = 100
    press(tab.panels.learning.learn)
    assert wait(lambda: s.exp.engine.iteration >= 500)
    press(tab.panels.learning.pause)
    assert not np.allclose(s.exp.snapshot.p_tip, initial)
    press(tab.panels.learning.reset)
    assert s.exp.engine.iteration == 0
    np.testing.assert_array_equal(s.exp.snapshot.p_tip, initial)
    np.testing.assert_allclose(s.scene.tips.points, initial.reshape(-1, 3), atol=1e-6)
    assert s.exp.trajectory is None and not s.scene.trajectory_line.visible


def test_learn_while_learning_restarts_with_one_worker(tab: Tab) -> None:
    s = tab.session
    tab.panels.learning.speed.value = 50
    press(tab.panels.learning.learn)
    assert wait(lambda: s.exp.engine.iteration >= 1000)
    engine_before = s.exp.engine
    press(tab.panels.learning.learn)
    assert s.exp.engine is not engine_before
    assert s.exp.engine.iteration < 1000
    assert s.streams.learner.running
    for _ in range(20):
        press(tab.panels.learning.learn)
    cid = s.client.client_id
    learners = [t for t in threading.enumerate() if t.name == f"somik-learn-{cid}"]
    assert len(learners) == 1
    press(tab.panels.learning.pause)


def test_learning_to_the_end_reads_out_and_draws_the_trajectory(tab: Tab) -> None:
    short_learning(tab)
    s = tab.session
    traj = s.exp.trajectory
    assert s.exp.snapshot.iteration == SHORT
    assert s.scene.trajectory_line.visible and s.scene.waypoints.visible
    # the waypoints the readout gives, and the line through them in their order alone
    np.testing.assert_allclose(s.scene.waypoints.batched_positions, traj.p_tip, atol=1e-6)
    np.testing.assert_allclose(s.scene.trajectory_line.points[:, 0], traj.p_tip[:-1], atol=1e-6)
    np.testing.assert_allclose(s.scene.trajectory_line.points[:, 1], traj.p_tip[1:], atol=1e-6)
    assert tab.panels.learning.progress.value == pytest.approx(100.0)
    assert f"| {SHORT} / {SHORT} |" in tab.panels.learning.readouts.content
    x, qe, te, cursor = tab.panels.learning.error_plot.data
    assert x[0] == 0 and x[-1] == SHORT
    assert np.nanmax(np.where(np.isnan(cursor), np.nan, x)) == SHORT  # the cursor: now
    assert qe[-1] < qe[0]  # the quantisation error falls while learning
    assert np.all((te >= 0) & (te <= 1))


def test_a_readout_asked_as_the_tab_closes_stops_and_keeps_the_trajectory(tab: Tab) -> None:
    short_learning(tab)
    s = tab.session
    shown = s.exp.trajectory
    with s.lock:
        s.closed = True  # the readout asks it (read_out's should_stop)
        try:
            s.exp.read_out()
        finally:
            s.closed = False
    assert s.exp.trajectory is shown  # stopped: the last trajectory kept
    with s.lock:
        s.exp.read_out()
    assert s.exp.trajectory is not shown
    np.testing.assert_array_equal(s.exp.trajectory.q, shown.q)


def test_readout_dropdown_and_wrist_lattice(tab: Tab) -> None:
    short_learning(tab)
    s = tab.session
    tab.panels.learning.readout.value = "waypoints"
    assert s.exp.trajectory.method == "waypoints"
    dropped = s.exp.trajectory.metrics.get("waypoints_dropped", 0)
    assert len(s.exp.trajectory.p_tip) + dropped == 100  # the paper's readout: every neuron
    tab.panels.learning.wrist.value = True
    assert s.scene.wrist.visible and s.scene.wrist_edges.visible
    np.testing.assert_allclose(
        s.scene.wrist.points, s.exp.snapshot.p_wrist.reshape(-1, 3), atol=1e-6
    )
    tab.panels.learning.wrist.value = False
    assert not s.scene.wrist.visible


def test_lattice_size_and_seed_widgets_rebuild_the_engine(tab: Tab) -> None:
    s = tab.session
    tab.panels.learning.rows.value = 4
    tab.panels.learning.cols.value = 6
    assert s.exp.engine.learning.rows == 4 and s.exp.engine.learning.cols == 6
    assert s.scene.tips.points.shape == (24, 3)
    assert s.scene.edges.points.shape == (4 * 5 + 3 * 6, 2, 3)
    lattice_seed_0 = s.exp.snapshot.p_tip.copy()
    tab.panels.learning.seed.value = 7
    assert s.exp.config.learning.seed == 7
    assert not np.allclose(s.exp.snapshot.p_tip, lattice_seed_0)
    tab.panels.learning.seed.value = 0
    np.testing.assert_array_equal(s.exp.snapshot.p_tip, lattice_seed_0)


def test_schedule_table_preset_and_rows(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    panels.learning.preset.value = "fast"
    assert s.exp.config.learning.schedule == PRESETS["fast"].phases
    assert s.exp.config.learning.iterations == PRESETS["fast"].iterations
    assert panels.learning.iterations.value == PRESETS["fast"].iterations
    assert len(panels.learning._schedule_rows) == len(PRESETS["fast"].phases)
    press(panels.learning.add_row)
    assert len(s.exp.config.learning.schedule) == len(PRESETS["fast"].phases) + 1
    assert len(panels.learning._schedule_rows) == len(PRESETS["fast"].phases) + 1
    assert panels.learning.preset.value == "custom"
    press(panels.learning.remove_row)
    assert s.exp.config.learning.schedule == PRESETS["fast"].phases
    assert panels.learning.preset.value == "fast"
    panels.learning._schedule_rows[0].value = (50.0, 6.0, 0.4)
    assert s.exp.config.learning.schedule[0].alpha == pytest.approx(0.4)
    assert panels.learning.preset.value == "custom"
    while len(s.exp.config.learning.schedule) > 1:
        press(panels.learning.remove_row)
    press(panels.learning.remove_row)  # an empty schedule is refused
    assert len(s.exp.config.learning.schedule) == 1
    assert "at least one phase" in tab.notes[-1][1]


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("widget", "label", "bad", "expect"),
    [
        ("path.start", "Start (m)", [float("nan"), 0.0, 1.0], "finite"),
        ("path.end", "End (m)", [0.0, 0.0, 1.0], "must differ"),
        ("path.phi_end", "φ end (°)", float("inf"), "finite"),
        ("learning.rows", "Rows", 0, "learning.rows"),
        ("learning.rows", "Rows", 2000, "at most 10000"),
        ("learning.iterations", "Iterations", 0, "learning.iterations"),
        ("tracking.fields.duration_s", "Duration (s)", 0.0, "duration_s"),
        ("tracking.fields.rate_hz", "Control rate (Hz)", 10.0, "rate_hz"),
        ("learning.speed", "Iterations per frame", 0, "speed"),
    ],
)
def test_invalid_input_typed_in_the_browser_notifies_and_restores(
    tab: Tab, widget: str, label: str, bad: object, expect: str
) -> None:
    """The bad value comes over the websocket as a browser sends it; the tab gets the
    notification and the widget's last valid value back; the session keeps its state."""
    s = tab.session
    panel, *names = widget.split(".")
    handle = getattr(tab.panels, panel)
    for name in names:
        handle = handle[name] if isinstance(handle, dict) else getattr(handle, name)
    before_value, before_config = handle.value, s.exp.config
    uuid = tab.probe.uuid(label)
    t0 = tab.probe.set_value(label, bad)
    assert wait(lambda: any(expect in body for _, body in tab.probe.notifications))
    assert expect in tab.notes[-1][1]
    restored = tab.probe.first_update(uuid, t0, lambda u: "value" in u)
    assert restored is not None
    assert wait(lambda: tuple(np.atleast_1d(tab.probe.widgets[uuid]["props"].get("value", ())))
                == tuple(np.atleast_1d(before_value)))
    assert handle.value == before_value
    assert s.exp.config == before_config


@pytest.mark.parametrize(
    ("row", "bad", "expect"),
    [
        (0, (100.0, 20.0, 1.5), "alpha must be in (0, 1]"),
        (1, (50.0, 16.0, 0.25), "increasing until"),
        (0, (100.0, -1.0, 0.35), "radius N must be in [0, 10000]"),
        (0, (99.5, 20.0, 0.35), "whole iteration"),
    ],
)
def test_invalid_schedule_rows_notify_and_restore(
    tab: Tab, row: int, bad: tuple[float, float, float], expect: str
) -> None:
    s = tab.session
    handle = tab.panels.learning._schedule_rows[row]
    before_value, before_schedule = handle.value, s.exp.config.learning.schedule
    handle.value = bad
    assert handle.value == before_value
    assert s.exp.config.learning.schedule == before_schedule
    assert expect in tab.notes[-1][1]


def test_invalid_gain_is_refused(tab: Tab) -> None:
    s = tab.session
    before, shown = s.exp.config.tracking.kp, tab.panels.tracking.kp[1].value
    tab.panels.tracking.kp[1].value = -5.0
    assert s.exp.config.tracking.kp == before
    assert tab.panels.tracking.kp[1].value == shown
    assert ">= 0" in tab.notes[-1][1]


# -- path and handles -----------------------------------------------------------------------------


def test_path_widgets_move_the_handles_and_axis_arrows(tab: Tab) -> None:
    s = tab.session
    tab.panels.path.start.value = (0.2, 0.0, 0.8)
    assert s.exp.config.path.start == (0.2, 0.0, 0.8)
    np.testing.assert_allclose(s.scene.start_handle.position, (0.2, 0.0, 0.8))
    np.testing.assert_allclose(s.scene.path_line.points[0], [[0.2, 0, 0.8], [0.485, 0, 0.321]],
                               atol=1e-6)
    tab.panels.path.phi_end.value = 90.0
    assert s.exp.path.phi_end == pytest.approx(np.pi / 2)
    tail, head = s.scene.axis_arrows.points[1]
    direction = (head - tail) / np.linalg.norm(head - tail)
    np.testing.assert_allclose(direction, (1.0, 0.0, 0.0), atol=1e-6)  # 90 deg: horizontal
    tab.panels.path.phi_start.value = 0.0
    tail, head = s.scene.axis_arrows.points[0]
    np.testing.assert_allclose((head - tail) / np.linalg.norm(head - tail), (0, 0, 1), atol=1e-6)


def test_dragging_a_handle_keeps_it_in_the_arm_plane_unless_3d(tab: Tab) -> None:
    s = tab.session
    assert wait(lambda: "/path/end" in tab.probe.node_owner)
    tab.probe.drag("/path/end", (0.4, 0.1, 0.4))
    assert wait(lambda: s.exp.config.path.end != (0.485, 0.0, 0.321))
    assert s.streams.relearn.wait_idle()
    np.testing.assert_allclose(s.exp.config.path.end, (0.4, 0.0, 0.4), atol=1e-9)
    np.testing.assert_allclose(tab.panels.path.end.value, (0.4, 0.0, 0.4), atol=1e-9)
    assert s.scene.end_handle.active_axes == (True, False, True)
    tab.panels.path.mode_3d.value = True
    assert s.scene.end_handle.active_axes == (True, True, True)
    tab.probe.drag("/path/end", (0.4, 0.1, 0.4))
    assert wait(lambda: s.exp.config.path.end[1] != 0.0)
    assert s.streams.relearn.wait_idle()
    np.testing.assert_allclose(s.exp.config.path.end, (0.4, 0.1, 0.4), atol=1e-9)
    tab.panels.path.start.value = (0.1, 0.2, 0.8)
    tab.panels.path.mode_3d.value = False  # back to planar: the start joins the end's plane
    start = np.array(s.exp.config.path.start)
    normal = np.array([-0.1, 0.4]) / np.hypot(0.1, 0.4)
    assert abs(start[:2] @ normal) < 1e-9
    assert start[2] == pytest.approx(0.8)


def test_live_relearn_follows_the_dragged_handle(tab: Tab) -> None:
    s = tab.session
    tab.panels.learning.iterations.value = 3000
    tab.panels.path.live.value = True  # learns the current path at once, whole schedule
    assert wait(lambda: s.exp.engine.total == 3000 and s.exp.engine.done
                and not s.streams.relearn.busy)
    assert s.exp.trajectory is not None
    s.streams.relearn_latency_ms = None
    assert wait(lambda: "/path/end" in tab.probe.node_owner)
    t0 = tab.probe.drag("/path/end", (0.45, 0.0, 0.35))
    assert wait(lambda: s.streams.relearn_latency_ms is not None and not s.streams.relearn.busy)
    assert s.exp.engine.done and s.exp.engine.total == 2000  # while dragging: the fast preset
    assert s.exp.engine.learning.schedule == PRESETS["fast"].phases
    traj = s.exp.trajectory
    assert traj is not None
    # the learned path ends near the new end point (reachable: within a few mm)
    assert np.linalg.norm(traj.p_tip[-1] - np.array([0.45, 0.0, 0.35])) < 0.01
    assert tab.probe.wait_for(lambda: tab.probe.count("/trajectory/line", t0) >= 1)
    tab.probe.release("/path/end")  # released: the whole schedule, as Learn would give
    assert wait(lambda: s.exp.engine.total == 3000 and s.exp.engine.done
                and not s.streams.relearn.busy)
    assert s.exp.engine.learning.schedule == s.exp.config.learning.schedule
    np.testing.assert_allclose(s.exp.config.path.end, (0.45, 0.0, 0.35))


# -- tracking -------------------------------------------------------------------------------------


def test_track_then_play_moves_the_arm_and_scrub_and_speed(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    short_learning(tab)
    panels.tracking.fields['duration_s'].value = 0.5
    panels.tracking.play_speed.value = "4x"
    assert s.view.play_speed == 4.0
    press(panels.tracking.track)
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
    r = s.exp.result
    assert panels.tracking.timeline.max == pytest.approx(float(r.t[-1]))
    assert len(panels.tracking.joint_plots) == s.exp.chain.n_joints
    t, q_ref_deg, q_deg, cursor = panels.tracking.joint_plots[1].data
    curve = np.isnan(cursor)  # the two points of the time cursor (at t = 0) aside
    assert np.sum(~curve) == 2 and np.all(t[~curve] == 0.0)
    stride = max(1, len(r.t) // s.options.plot_points)
    np.testing.assert_allclose(t[curve], r.t[::stride])
    np.testing.assert_allclose(q_ref_deg[curve], np.degrees(r.q_ref[::stride, 1]), atol=1e-6)
    np.testing.assert_allclose(q_deg[curve], np.degrees(r.q[::stride, 1]), atol=1e-6)
    t_err, error_mm, cursor = panels.tracking.error_plot_track.data
    curve = np.isnan(cursor)
    np.testing.assert_allclose(t_err[curve], r.t[::stride])
    expected_mm = 1000 * np.linalg.norm(r.p_tip - r.p_tip_ref, axis=1)[::stride]
    np.testing.assert_allclose(error_mm[curve], expected_mm, rtol=1e-9)
    rms = r.metrics["rms_error_deg"]
    assert f"| RMS joint error (deg) | {rms:.4g} |" in panels.tracking.metrics.content
    final = metrics.metric("final_tip_error_m").number(r.metrics["final_tip_error_m"])
    assert f"| Final tip error (mm) | {final} |" in panels.tracking.metrics.content
    for key in r.metrics:
        if "_rad" in key:
            assert key.replace("_rad", "_deg") in r.metrics  # shown once, in deg
            continue
        label = metrics.metric(key).text
        assert f"| {label} |" in panels.tracking.all_metrics.content
        assert "_" not in label  # words, not identifiers
    assert s.scene.ghost_skeleton.visible and s.scene.reference.visible

    frame_pose = s.scene.arm.frames[2]
    pose0 = np.array(frame_pose.wxyz)
    press(panels.tracking.play)
    assert panels.tracking.play.label == "Pause"
    assert wait(lambda: s.view.play_t > 0.2)
    assert not np.allclose(frame_pose.wxyz, pose0)  # the arm moved
    assert wait(lambda: not s.streams.player.running)  # played to the end (no loop)
    assert panels.tracking.play.label == "Play"
    assert s.view.play_t == pytest.approx(float(r.t[-1]))
    panels.tracking.timeline.value = 0.25
    assert s.view.play_t == pytest.approx(0.25)
    k = int(np.searchsorted(r.t, 0.25))
    assert s.scene.trail.points.shape[0] == k  # trail of k+1 samples: k segments
    panels.tracking.loop.value = True
    press(panels.tracking.play)
    time.sleep(0.5)
    assert s.streams.player.running  # looping: does not stop at the end
    press(panels.tracking.play)
    assert not s.streams.player.running and panels.tracking.play.label == "Play"


def test_tracking_widgets_set_the_experiment(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    panels.tracking.fields['rate_hz'].value = 500.0
    panels.tracking.fields['settle_s'].value = 0.2
    panels.tracking.fields['profile'].value = "quintic"
    assert s.exp.config.tracking.waypoint_timing == "sequence"
    panels.tracking.fields['waypoint_timing'].value = "s"
    assert s.exp.config.tracking.waypoint_timing == "s"
    panels.tracking.fields['gravity_compensation'].value = True
    panels.tracking.fields['velocity_feedforward'].value = True
    panels.tracking.kp[0].value = 250.0
    panels.tracking.kd[3].value = 5.0
    tr = s.exp.config.tracking
    assert tr.rate_hz == 500.0 and tr.profile == "quintic" and tr.settle_s == 0.2
    assert tr.gravity_compensation and tr.velocity_feedforward
    # the bundled arm's gains from the arm are the paper's; editing one sets them all by hand
    kp = list(per_joint("kp", PAPER_DRIVE["kp"], 4))
    kd = list(per_joint("kd", PAPER_DRIVE["kd"], 4))
    kp[0], kd[3] = 250.0, 5.0
    assert tr.kp == tuple(kp)
    assert tr.kd == tuple(kd)
    assert panels.tracking.gains_from_arm.value is False
    panels.tracking.gains_from_arm.value = True
    assert s.exp.config.tracking.kp == s.exp.config.tracking.kd == ()
    assert [h.value for h in panels.tracking.kp] == [2000.0] * 4


def test_play_before_track_says_what_to_do(tab: Tab) -> None:
    press(tab.panels.tracking.play)
    assert "press Track first" in tab.notes[-1][1]
    assert tab.panels.tracking.play.label == "Play"


# -- export ---------------------------------------------------------------------------------------


def test_downloads_of_trajectory_tracking_and_config(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    press(panels.export.download_trajectory)
    assert "no learned trajectory yet" in tab.notes[-1][1]
    short_learning(tab)
    press(panels.export.download_trajectory)
    lines = tab.downloads["traj.csv"].decode().splitlines()
    assert lines[0].startswith("s,")
    assert len(lines) == 1 + len(s.exp.trajectory.s)
    press(panels.export.download_config)
    assert loads_config(tab.downloads["somik.toml"].decode()) == s.exp.config
    panels.tracking.fields['duration_s'].value = 0.3
    press(panels.tracking.track)
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
    press(panels.export.download_tracking)
    lines = tab.downloads["track.csv"].decode().splitlines()
    assert len(lines) == 1 + len(s.exp.result.t)


def test_load_config_upload(tab: Tab) -> None:
    s, panels = tab.session, tab.panels

    def upload(name: str, content: bytes) -> str:
        n = len(tab.notes)
        tab.probe.upload("Load config", name, content)
        assert wait(lambda: len(tab.notes) > n)
        return tab.notes[-1][1]

    config = dataclasses.replace(
        SomikConfig(),
        learning=dataclasses.replace(SomikConfig().learning, rows=5, cols=7, seed=3),
    )
    text = dumps_config(config).replace('urdf = ""', 'urdf = "/etc/passwd"')
    short_learning(tab)
    assert panels.top.status.content.startswith("**somik**: learned")
    assert "[robot] section was ignored" in upload("lesson.toml", text.encode())
    # the status line tells the new, unlearned lattice, not the run before it
    assert panels.top.status.content == (
        "**somik**: not learned yet (loaded lesson.toml): press Learn")
    assert s.exp.config.learning.rows == 5 and s.exp.config.learning.cols == 7
    learning = panels.learning
    assert learning.rows.value == 5 and learning.cols.value == 7 and learning.seed.value == 3
    assert s.scene.tips.points.shape == (35, 3)
    assert s.exp.config.robot == SomikConfig().robot  # the arm stays the server's

    before = s.exp.config
    assert "learning.rows" in upload("bad.toml", b"[learning]\nrows = -3\n")
    assert "unknown key learnin" in upload("bad.toml", b"[learnin]\n")
    assert "at most 1000000 are read" in upload("big.toml", b"#" * 1_200_000)
    assert "not UTF-8" in upload("bin.toml", b"\xff\xfe\x00")
    assert "not valid TOML" in upload("half.toml", b"[learning\nrows = ")
    assert s.exp.config == before


def test_record_scene_downloads_a_self_contained_html_replay(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    press(panels.export.record)
    assert panels.export.record.label.startswith("Stop recording (")
    panels.learning.iterations.value = SHORT
    panels.learning.speed.value = 20
    press(panels.learning.learn)
    assert wait(lambda: s.exp.engine.done and not s.streams.learner.running)
    recorder = s.recorder
    # the label says how much is recorded: the replay's seconds and its frames
    assert panels.export.record.label == (
        f"Stop recording ({recorder.duration_s:.0f} s, {recorder.frames} frames) and download "
        "HTML")
    assert recorder.frames >= SHORT // 20
    press(panels.export.record)
    assert panels.export.record.label == "Record scene"
    payload = replay_payload(tab.downloads["somik-replay.html"])
    names = [m.get("name") for _, m in payload["messages"]]
    assert "/arm" in names and "/path/start" in names  # the whole scene, re-created
    assert names.count("/som/tips") >= SHORT // 20  # every streamed lattice frame
    # the replay holds everything recorded: as long as the label said, every frame in it
    assert payload["durationSeconds"] == pytest.approx(recorder.duration_s, abs=1e-6)
    times = [t for t, _ in payload["messages"]]
    assert len(set(times)) >= recorder.frames - 1  # a frame at every tick of the clock


def replay_payload(content: bytes) -> dict:
    """The recording embedded in a downloaded HTML replay (viser's serialized messages)."""
    html = content.decode()
    assert html.startswith("<!doctype html>")
    marker = 'window.__VISER_EMBED_DATA__="'
    start = html.index(marker) + len(marker)
    data = base64.b64decode(html[start : html.index('"', start)])
    inner_size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=inner_size)
    n = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8 : 8 + n])


def test_save_replay_holds_the_whole_learning_and_tracking_run_without_recording(
    tab: Tab,
) -> None:
    s, panels = tab.session, tab.panels
    press(panels.export.save_replay)  # nothing learned yet: one line says so
    assert "press Learn first" in tab.notes[-1][1]
    short_learning(tab)
    panels.tracking.fields['duration_s'].value = 0.3
    press(panels.tracking.track)
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
    press(panels.export.save_replay)
    payload = replay_payload(tab.downloads["somik-replay.html"])
    names = [m.get("name") for _, m in payload["messages"]]
    frames = len(s.exp.timeline)
    assert names.count("/som/tips") >= frames  # every recorded lattice
    assert names.count("/track/trail") >= 5  # the tracking run, played
    # at Replay's 1x: 25 frames a second, the learning run then the tracking run
    run_s = float(s.exp.result.t[-1])
    assert payload["durationSeconds"] == pytest.approx(frames / 25 + run_s, rel=0.2)
    assert s.recorder is None and s.scene.recorder is None  # the tab records nothing more
    assert s.view.shown_iteration is None and s.scene.trail.visible  # as it was


# -- sessions -------------------------------------------------------------------------------------


def test_tabs_are_independent_sessions(app: App, tab: Tab) -> None:
    other = Tab(app)
    try:
        assert other.session is not tab.session
        assert other.session.scene is not tab.session.scene
        tab.panels.learning.speed.value = 50
        press(tab.panels.learning.learn)
        assert wait(lambda: tab.session.exp.engine.iteration > 200)
        assert other.session.exp.engine.iteration == 0
        other.panels.learning.rows.value = 3
        assert tab.session.exp.config.learning.rows == 10
        press(tab.panels.learning.pause)
    finally:
        other.close(app)


def test_closing_a_tab_stops_its_workers_and_frees_its_state(app: App) -> None:
    t = Tab(app)
    s = t.session
    t.panels.learning.speed.value = 10
    press(t.panels.learning.learn)
    assert wait(lambda: s.exp.engine.iteration > 50)
    t.close(app)
    st = s.streams
    workers = (st.learner, st.player, st.replayer, st.relearn, st.tracker)
    assert wait(lambda: not any(w.alive for w in workers))
    assert s.closed and s.exp.engine is None and s.exp.snapshot is None and s.exp.trajectory is None


def test_a_tab_closing_while_track_reads_the_lattice_out_logs_nothing(
    tab: Tab, capfd: pytest.CaptureFixture[str]
) -> None:
    """Track with no learned trajectory reads the lattice out first; the tab closes during that
    readout (it stops, nothing read out): the simulation never starts, no error is shown or
    printed."""
    s = tab.session
    assert s.exp.trajectory is None
    asked: list[bool] = []

    def closing() -> bool:  # the tab closes while the readout runs
        s.closed = True
        asked.append(True)
        return True

    s.exp.cancelled = closing
    capfd.readouterr()
    try:
        press(tab.panels.tracking.track)
        assert wait(lambda: not s.streams.tracker.busy)
    finally:
        s.exp.cancelled = lambda: s.closed
        s.closed = False
    assert asked and s.exp.trajectory is None and s.exp.result is None
    assert s.streams.tracker.runs >= 1
    assert "Traceback" not in capfd.readouterr().err
    assert not [note for note in tab.notes if note[0] == "Error"]


# -- command line ---------------------------------------------------------------------------------


def test_loopback_detection() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2")


def test_an_empty_host_is_named_every_interface(capsys: pytest.CaptureFixture[str]) -> None:
    announce(shown_url("", 8080), "")
    out = capsys.readouterr().out
    assert "serving at http://127.0.0.1:8080" in out
    assert "bound to every interface (an empty --host);" in out


@pytest.mark.slow
def test_serve_prints_the_url_and_warns_off_loopback() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "somik", "serve", "--host", "0.0.0.0", "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        lines: list[str] = []
        assert proc.stdout is not None
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not any("warning" in x for x in lines):
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
        text = "".join(lines)
        assert "somik: serving at http://127.0.0.1:" in text
        assert "anyone who can reach" in text
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--urdf", "/nonexistent/arm.urdf"], "/nonexistent/arm.urdf"),
        (["--config", "/nonexistent/somik.toml"], "does not exist"),
    ],
)
@pytest.mark.slow
def test_serve_refuses_a_missing_urdf_or_config_with_status_2(
    args: list[str], expect: str
) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "somik", "serve", "--port", "0", *args],
        capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 2
    assert expect in out.stderr and "Traceback" not in out.stderr


@pytest.mark.slow
def test_serve_rejects_a_bad_port_with_status_2() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "somik", "serve", "--port", "70000"],
        capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 2
    assert "--port must be in [0, 65535]" in out.stderr
    assert "Traceback" not in out.stderr


# -- another arm -----------------------------------------------------------------------------------

GENERAL_URDF = """<?xml version="1.0"?>
<robot name="skew3">
  <link name="base"/>
  <link name="a"><inertial><mass value="1.0"/><origin xyz="0 0 0.15"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="b"><inertial><mass value="0.8"/><origin xyz="0.15 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="c"><inertial><mass value="0.5"/><origin xyz="0 0.1 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tool_tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0 0 0.3"/><axis xyz="1 1 0"/><limit lower="-2" upper="2" effort="50" velocity="3"/>
  </joint>
  <joint name="j3" type="revolute"><parent link="b"/><child link="c"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 1"/><limit lower="-2" upper="2" effort="50" velocity="3"/>
  </joint>
  <joint name="tool" type="fixed"><parent link="c"/><child link="tool_tip"/>
    <origin xyz="0 0.2 0"/></joint>
</robot>
"""


@pytest.mark.slow
def test_a_general_chain_without_meshes_learns_and_tracks(tmp_path) -> None:
    urdf = tmp_path / "skew3.urdf"
    urdf.write_text(GENERAL_URDF)
    path = dataclasses.replace(SomikConfig().path, start=(0.3, 0.2, 0.5), end=(0.1, 0.4, 0.3))
    config = dataclasses.replace(
        SomikConfig(),
        robot=dataclasses.replace(SomikConfig().robot, urdf=str(urdf)),
        path=path,
        tracking=dataclasses.replace(SomikConfig().tracking, duration_s=0.3, kp=(50.0,)),
    )
    other = App(config, host="127.0.0.1", port=0)
    try:
        t = Tab(other)
        s = t.session
        assert not s.exp.plane.holds_handles and s.scene.arm is None
        assert s.scene.arm_skeleton.visible  # no meshes: a line skeleton of the chain
        assert not s.scene.workspace.visible  # no arm plane
        assert s.scene.end_handle.active_axes == (True, True, True)
        assert len(t.panels.tracking.kp) == 3
        short_learning(t)
        press(t.panels.tracking.track)
        assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
        press(t.panels.tracking.play)
        assert wait(lambda: not s.streams.player.running)
        np.testing.assert_allclose(
            s.scene.arm_skeleton.points[-1, 1], s.exp.result.p_tip[-1], atol=1e-5
        )
        t.close(other)
    finally:
        other.stop()


def test_a_large_lattice_is_drawn_less_often_within_the_stream_budget() -> None:
    budget_app = App(
        SomikConfig(), host="127.0.0.1", port=0,
        options=StreamOptions(max_stream_bytes_per_s=5 * 1800),  # 5 frames/s of a 10x10 lattice
    )
    try:
        t = Tab(budget_app)
        s = t.session
        # sent compact (its full frame, 100 * 12 + 180 * 24 bytes, is over the budget at 50/s)
        assert s.scene.compact and s.scene.lattice_bytes() == 100 * (6 + 12)
        t.panels.learning.speed.value = 5
        drawn0, frames0 = s.scene.frames, s.streams.learner.frames
        press(t.panels.learning.learn)
        time.sleep(1.0)
        press(t.panels.learning.pause)
        learned = s.streams.learner.frames - frames0
        drawn = s.scene.frames - drawn0
        assert learned >= 20  # learning keeps its pace ...
        assert drawn <= 5 + 3  # ... while at most 5 frames/s are drawn (+ Learn, Pause, slack)
        # the frame in flight at Pause stops at the engine's next slice
        assert 5 * (learned - 1) < s.exp.engine.iteration <= 5 * learned
        t.close(budget_app)
    finally:
        budget_app.stop()


def test_a_recording_stops_and_downloads_at_its_size_limit() -> None:
    small = App(
        SomikConfig(), host="127.0.0.1", port=0,
        options=StreamOptions(max_recording_bytes=20 * 5532),  # 20 lattice frames
    )
    try:
        t = Tab(small)
        s = t.session
        press(t.panels.export.record)
        t.panels.learning.speed.value = 5
        press(t.panels.learning.learn)
        assert wait(lambda: "somik-replay.html" in t.downloads)
        assert s.recorder is None and t.panels.export.record.label == "Record scene"
        assert "stopped at its limit" in t.notes[-1][1]
        assert s.streams.learner.running  # learning goes on
        press(t.panels.learning.pause)
        t.close(small)
    finally:
        small.stop()


def test_widget_changes_during_playback_do_not_deadlock(tab: Tab) -> None:
    """The player shows the time in the timeline widget while it holds the state lock; widget
    callbacks take the GUI lock and then the state lock. Both at once for a while: no hang."""
    s, panels = tab.session, tab.panels
    short_learning(tab)
    panels.tracking.fields['duration_s'].value = 0.5
    press(panels.tracking.track)
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
    panels.tracking.loop.value = True
    press(panels.tracking.play)
    done = threading.Event()

    def churn() -> None:
        for i in range(60):
            # set_shown: GUI lock, then state lock
            panels.top.show_groups["Lattice"].value = bool(i % 2)
            # set_tracking: likewise (marks the run stale)
            panels.tracking.fields['rate_hz'].value = 1000.0 + i
        done.set()

    worker = threading.Thread(target=churn, daemon=True)
    worker.start()
    assert done.wait(30.0), "GUI callbacks and the player deadlocked"
    assert s.streams.player.running
    assert "previous tracking settings" in panels.tracking.metrics.content
    press(panels.tracking.play)
    panels.learning.seed.value = 3  # a new lattice: the run is cleared, and the player stops
    assert s.exp.result is None and not s.streams.player.running
    assert "press **Track**" in panels.tracking.metrics.content


def test_learning_options_offer_every_choice_of_the_config(tab: Tab) -> None:
    s, options = tab.session, tab.panels.learning.learning_options
    assert {"sampling", "distance", "neighbourhood", "orient"} <= set(options)
    for name, handle in options.items():
        if isinstance(handle.value, bool):
            choice = not handle.value
        elif isinstance(handle.value, str):
            choice = next(o for o in handle.options if o != handle.value)
        else:  # a number: a little more
            choice = type(getattr(s.exp.config.learning, name))(handle.value * 2)
        handle.value = choice
        assert getattr(s.exp.config.learning, name) == choice
        assert getattr(s.exp.engine.learning, name) == choice  # the engine was rebuilt with it


# -- the learning timeline, the Show folder, nothing stale, labels (issue 10) ---------------------


def test_lesson_pace_is_on_by_default_and_streams_the_planned_frames(app: App) -> None:
    t = Tab(app, lesson=True)
    try:
        s = t.session
        assert t.panels.learning.lesson.value and s.view.lesson_pace
        press(t.panels.learning.learn)
        assert wait(lambda: s.exp.engine.iteration >= 3)
        press(t.panels.learning.pause)
        # every frame ends on the lesson plan (Table 1's first phase: 100 iterations in 4 s at
        # 50 frames/s, half an iteration a frame), not on Iterations per frame (50)
        assert s.exp.engine.iteration in set(s.streams._pace.tolist())
        assert s.exp.engine.iteration < 50
        t.panels.learning.lesson.value = False
        assert s.streams._pace is None
    finally:
        t.close(app)


def test_presentation_mode_from_the_address_or_the_checkbox(app: App, tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    assert not s.view.presenting and panels.top.style.content == ""
    panels.top.presenting.value = True
    assert s.view.presenting and "font-size" in panels.top.style.content
    # the camera looks at the arm plane head-on (along its normal), z up
    camera = s.client.camera
    view = np.asarray(camera.look_at) - np.asarray(camera.position)
    azimuth = s.exp.azimuth()
    normal = np.array([-np.sin(azimuth), np.cos(azimuth), 0.0])
    assert view / np.linalg.norm(view) == pytest.approx(normal, abs=1e-6)
    panels.top.presenting.value = False
    assert not s.view.presenting and panels.top.style.content == ""
    before = set(app.sessions)
    probe = Probe(f"ws://127.0.0.1:{app.port}/present")  # ?websocket=ws://HOST:PORT/present
    try:
        assert wait(lambda: set(app.sessions) - before, 30.0)
        other = app.sessions[max(set(app.sessions) - before)]
        assert wait(lambda: other.view.presenting, 30.0)
        assert other.tabs.top.presenting.value
        # the view resized (to a narrow, tall one): framed again for its new aspect
        camera = other.client.camera
        reported = (2.0, -2.0, 1.5)  # where the probe says its camera is
        assert wait(lambda: not np.allclose(camera.position, reported), 30.0)  # framed
        framed = np.array(camera.position) - np.array(camera.look_at)
        probe.send_camera(image_width=600, image_height=900)
        assert wait(lambda: camera.image_width == 600
                    and not np.allclose(camera.position, reported), 30.0)
        assert wait(lambda: np.linalg.norm(camera.position - camera.look_at)
                    > 1.2 * np.linalg.norm(framed))  # farther away: the arm fits the narrow view
        # a camera the tab moves itself (same size) is left where the tab put it
        probe.send_camera(image_width=600, image_height=900)
        assert wait(lambda: np.allclose(camera.position, reported), 30.0)
    finally:
        probe.close()


def test_path_fields_show_lengths_to_a_tenth_of_a_mm_and_angles_to_a_hundredth(
    tab: Tab,
) -> None:
    s, panels = tab.session, tab.panels
    s.do(lambda e: e.set_path(end=(0.45, -1e-7, 0.31380172), phi_end_deg=69.1523803))
    assert panels.path.end.value == (0.45, 0.0, 0.3138)
    assert panels.path.phi_end.value == 69.15
    assert s.exp.config.path.end == (0.45, -1e-7, 0.31380172)  # the path keeps its numbers


def test_tracking_fields_and_gains_show_the_digits_that_matter(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    s.do(lambda e: e.set_tracking(duration_s=2.3718264, settle_tolerance_m=0.00123456,
                                  damping_ratio=0.7071067811), keeps_lattice=True)
    fields = panels.tracking.fields
    assert fields["duration_s"].value == 2.372  # 4 significant digits
    assert fields["settle_tolerance_m"].value == 0.0012  # 0.1 mm
    assert fields["damping_ratio"].value == 0.7071
    s.do(lambda e: e.set_tracking(settle_tolerance_m=5e-5), keeps_lattice=True)
    assert fields["settle_tolerance_m"].value == 5e-5  # under 1 mm: not rounded to 0
    assert s.exp.config.tracking.duration_s == 2.3718264  # the config keeps its numbers
    s.do(lambda e: e.set_gain("kp", 1, 25426.0309579), keeps_lattice=True)
    assert panels.tracking.kp[1].value == 25426.0  # whole digits kept, no noise after them
    s.do(lambda e: e.set_gain("kd", 0, 0.123456789), keeps_lattice=True)
    assert panels.tracking.kd[0].value == 0.1235


def test_slow_steps_learn_one_iteration_a_frame_and_draw_the_neurons_moves(tab: Tab) -> None:
    s, panels, probe = tab.session, tab.panels, tab.probe
    panels.learning.slow_steps.value = True
    press(panels.learning.learn)
    seen: set[int] = set()
    assert wait(lambda: seen.add(s.exp.engine.iteration) or s.exp.engine.iteration >= 3, 60.0)
    press(panels.learning.pause)
    assert {1, 2, 3} <= seen  # one iteration at a time
    assert probe.wait_for(lambda: probe.node_visible.get("/som/moves") is True)
    # the moves end on the neurons drawn: N(t) = 20 moves the whole 10 x 10 lattice
    ends = s.scene.moves.points[:, 1]
    tips = s.scene.tips.points
    assert len(ends) == 100
    assert np.abs(ends[:, None, :] - tips[None]).max(axis=2).min(axis=1).max() < 1e-6
    assert s.scene.target.visible and s.scene.bmu.visible and s.scene.neighbourhood.visible
    press(panels.learning.reset)  # back to the initial lattice: no moves to draw
    assert probe.wait_for(lambda: probe.node_visible.get("/som/moves") is False)
    panels.learning.slow_steps.value = False


@pytest.mark.slow
def test_learning_time_scrubs_the_recorded_lattice_without_learning(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    panels.learning.iterations.value = 2000
    panels.learning.speed.value = 37  # frames of any size: the timeline stops at its own iterations
    press(panels.learning.learn)
    assert wait(lambda: s.exp.engine.done and not s.streams.learner.running, 30.0)
    timeline = s.exp.timeline
    np.testing.assert_array_equal(timeline.iterations, timeline.planned)
    assert panels.learning.learning_time.max == 2000 and panels.learning.learning_time.value == 2000
    final = s.scene.tips.points.copy()
    final_info = panels.learning.trajectory_info.content

    def no_learning(*args, **kwargs):
        raise AssertionError("scrubbing stepped the SOM")

    s.exp.engine.step = no_learning
    panels.learning.learning_time.value = 150
    frame = timeline.at(150)
    assert s.view.shown_iteration == frame.iteration <= 150
    np.testing.assert_allclose(s.scene.tips.points, frame.p_tip.reshape(-1, 3), atol=1e-6)
    assert np.abs(s.scene.tips.points - final).max() > 0.01  # the picture changed
    np.testing.assert_allclose(s.scene.bmu.points[0], frame.p_tip[frame.bmu], atol=1e-6)
    assert "phase 2 of" in panels.top.phase.content  # Table 1's row 100-499 in force
    assert "**▶ 2**" in panels.learning.schedule_table.content
    assert not s.scene.waypoints.visible  # the learned path belongs to the final lattice
    # the readouts are the shown lattice's, and the status line says which lattice that is
    info = panels.learning.trajectory_info.content
    assert f"iteration {frame.iteration}** (of 2000 learned)" in info and info != final_info
    assert panels.top.status.content.startswith(
        f"**somik**: showing the lattice at iteration {frame.iteration} of the 2000 learned")
    x, _, _, cursor = panels.learning.error_plot.data
    assert x[~np.isnan(cursor)].tolist() == [frame.iteration, frame.iteration]
    assert np.isnan(cursor).sum() == len(timeline)  # the whole recording stays plotted
    assert s.exp.snapshot.iteration == 2000 and s.exp.engine.iteration == 2000

    panels.learning.replay_speed.value = "4x"
    press(panels.learning.replay)
    assert panels.learning.replay.label == "Stop replay"
    assert wait(lambda: not s.streams.replayer.running, 30.0)  # replays to the last frame
    assert s.view.shown_iteration == 2000 and panels.learning.replay.label == "Replay"
    assert panels.learning.trajectory_info.content == final_info
    assert panels.top.status.content.startswith("**somik**: learned: 2000 iterations")
    np.testing.assert_allclose(s.scene.tips.points, final, atol=1e-6)
    assert s.scene.waypoints.visible

    bad = tab.probe.set_value("Learning time", 1e9)
    assert wait(lambda: any("learning time must be" in b for _, b in tab.probe.notifications))
    assert bad and s.view.shown_iteration == 2000


def test_learning_time_says_at_which_iteration_a_large_lattices_metrics_were_measured(
    tab: Tab,
) -> None:
    s, panels = tab.session, tab.panels
    # 6400 samples x 1600 neurons: frames kept unmeasured
    s.do(lambda e: e.set_learning(rows=40, cols=40))
    panels.learning.iterations.value = 1200
    panels.learning.speed.value = 50
    start = s.exp.engine.measurements
    press(panels.learning.learn)
    assert wait(lambda: s.exp.engine.done and not s.streams.learner.running, 60.0)
    timeline = s.exp.timeline
    assert not timeline.measures_frames
    # measured: the history rows, the drawn frames (at most 10 a second), not every kept frame
    assert s.exp.engine.measurements - start < len(timeline)
    stale = [k for k in range(len(timeline))
             if timeline.frame(k).metrics_iteration != timeline.frame(k).iteration]
    frame = timeline.frame(stale[len(stale) // 2])
    panels.learning.learning_time.value = float(frame.iteration)
    assert s.view.shown_iteration == frame.iteration
    at = frame.metrics_iteration
    assert 0 <= at < frame.iteration
    readouts = panels.learning.readouts.content
    assert f"| {frame.iteration} / 1200 |" in readouts
    assert f"{1000.0 * frame.quantisation_error:.4g} (at iteration {at})" in readouts
    # the values are iteration at's
    fresh = SomEngine(s.exp.chain, s.exp.path, s.exp.config.learning)
    measured = fresh.step(at) if at else fresh.snapshot()
    assert measured.quantisation_error == frame.quantisation_error
    assert measured.topographic_error == frame.topographic_error


def test_show_checkboxes_hide_their_nodes_in_the_browser_at_once(tab: Tab) -> None:
    s, panels, probe = tab.session, tab.panels, tab.probe
    assert tuple(panels.top.show_groups) == (
        "Lattice", "Lattice edges", "Waypoints", "Path", "Trail", "Arm", "Ghost", "Workspace",
        "Handles",
    )
    short_learning(tab)
    panels.tracking.fields['duration_s'].value = 0.3
    press(panels.tracking.track)
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
    nodes = {
        "Lattice": ["/som/tips", "/som/bmu"],
        "Lattice edges": ["/som/edges"],
        "Waypoints": ["/trajectory/waypoints", "/trajectory/line"],
        "Path": ["/path/line", "/path/axis", "/path/unreachable"],
        "Trail": ["/track/trail", "/track/reference"],
        "Arm": ["/arm"],
        "Ghost": ["/ghost", "/ghost_skeleton"],
        "Workspace": ["/workspace"],
        "Handles": ["/path/start", "/path/end"],
    }
    for label, names in nodes.items():
        panels.top.show_groups[label].value = False
        assert probe.wait_for(lambda names=names: all(
            probe.node_visible.get(n) is False for n in names)), label
        for other, other_names in nodes.items():
            if other != label:  # the other groups stay as they were
                assert all(probe.node_visible.get(n, True) for n in other_names), (label, other)
        panels.top.show_groups[label].value = True
        assert probe.wait_for(lambda names=names: all(
            probe.node_visible.get(n) is True for n in names)), label
    # hidden nodes keep updating: learning and tracking go on behind them
    panels.top.show_groups["Lattice"].value = False
    press(panels.learning.step)  # learning is complete: Step says so, Learn restarts
    panels.learning.speed.value = 1000
    press(panels.learning.learn)
    assert wait(lambda: s.exp.engine.done and not s.streams.learner.running)
    assert not s.scene.tips.visible and s.scene.has_content("tips")
    np.testing.assert_allclose(s.scene.tips.points, s.exp.snapshot.p_tip.reshape(-1, 3), atol=1e-6)
    panels.top.show_groups["Lattice"].value = True
    assert s.scene.tips.visible


def test_the_arm_can_be_hidden_while_learning_and_comes_back_to_track(tab: Tab) -> None:
    s, panels, probe = tab.session, tab.panels, tab.probe
    assert probe.wait_for(lambda: probe.node_visible.get("/arm", True) is True)
    panels.top.arm_while_learning.value = "hidden"
    assert probe.wait_for(lambda: probe.node_visible.get("/arm") is False)
    short_learning(tab)  # the lattice streams, the arm stays hidden
    assert not s.scene.has_content("arm")
    panels.tracking.fields['duration_s'].value = 0.3
    press(panels.tracking.track)
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
    panels.tracking.timeline.value = 0.1  # a tracking frame poses the arm again
    assert probe.wait_for(lambda: probe.node_visible.get("/arm") is True)
    panels.top.arm_while_learning.value = "best unit"
    bad = probe.set_value("Arm while learning", "sideways")
    assert probe.wait_for(lambda: any("arm while learning" in b for _, b in probe.notifications))
    assert bad and s.view.arm_while_learning == "best unit"


def test_a_new_path_lattice_or_relearn_clears_the_tracking_run(tab: Tab) -> None:
    s, panels = tab.session, tab.panels

    def tracked() -> None:
        short_learning(tab)
        panels.tracking.fields['duration_s'].value = 0.3
        press(panels.tracking.track)
        assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
        assert s.scene.trail.visible and s.scene.ghost_skeleton.visible
        assert "RMS joint error (deg)" in panels.tracking.metrics.content

    def cleared() -> None:
        assert s.exp.result is None
        assert not s.scene.has_content("trail")
        assert not s.scene.has_content("ghost_skeleton") and not s.scene.has_content("reference")
        tracking = panels.tracking
        assert "press **Track**" in tracking.metrics.content
        assert tracking.all_metrics.content == ""
        assert all(len(p.data[0]) == 1
                   for p in (*tracking.joint_plots, tracking.error_plot_track))
        assert panels.tracking.timeline.value == 0.0
        # the status line has no tracked run left to speak of
        status = panels.top.status.content
        assert "tracked" not in status and "Play" not in status, status
        press(panels.tracking.play)
        assert "press Track first" in tab.notes[-1][1]

    tracked()
    panels.tracking.kp[1].value = 500.0  # new gains: the numbers are marked old, not thrown away
    assert s.exp.result is not None
    assert "previous tracking settings" in panels.tracking.metrics.content
    assert "tracking run stale" in panels.top.status.content
    panels.path.end.value = (0.45, 0.0, 0.35)  # a path edit
    cleared()
    tracked()
    panels.learning.rows.value = 8  # a new lattice
    cleared()
    tracked()
    panels.learning.preset.value = "fast"  # a new schedule
    cleared()
    tracked()
    panels.path.live.value = True  # a live re-learn
    assert wait(lambda: not s.streams.relearn.busy and s.exp.trajectory is not None, 30.0)
    cleared()
    x = panels.learning.error_plot.data[0]
    assert len(x) > 100 and x[0] == 0  # the re-learn's errors are plotted, not cleared


def test_the_status_line_is_right_after_a_handle_release(tab: Tab) -> None:
    s, probe = tab.session, tab.probe
    short_learning(tab)
    assert wait(lambda: "/path/end" in probe.node_owner)
    probe.drag("/path/end", (0.45, 0.0, 0.35))
    probe.release("/path/end")
    assert wait(lambda: not s.streams.relearn.busy
                and s.exp.config.path.end[0] == pytest.approx(0.45))
    assert s.status_text() == "not learned yet (path changed): press Learn"
    assert probe.wait_for(lambda: any(
        "(path changed): press Learn" in str(e["props"].get("_markdown", ""))
        for e in probe.elements.values()))


def test_every_option_widget_has_a_hint_and_labels_are_words(tab: Tab) -> None:
    panels = tab.panels
    learning, tracking = panels.learning, panels.tracking
    widgets = [*learning.learning_options.values(), *panels.top.show_groups.values(),
               learning.lesson, learning.speed, learning.learning_time, learning.replay,
               learning.replay_speed, learning.rows, learning.cols, learning.iterations,
               learning.seed, learning.wrist, *tracking.fields.values(), *tracking.kp,
               *tracking.kd]
    for handle in widgets:
        assert handle.hint, handle.label
        assert "_" not in handle.label, handle.label
    hint = panels.learning.learning_options["neighbourhood_n"].hint
    assert "radius" in hint and "width" in hint  # the configuration's own words
    assert "topographic error" in " ".join(
        str(e["props"].get("_markdown", "")) for e in tab.probe.elements.values()
    )
    tracking = panels.tracking
    for plot in (panels.learning.error_plot, *tracking.joint_plots, tracking.error_plot_track):
        assert plot.legend == {"live": False}  # no "--" value placeholders


def test_a_joint_that_does_not_move_gets_its_own_small_range(tab: Tab) -> None:
    s, panels = tab.session, tab.panels
    short_learning(tab)
    panels.tracking.fields['duration_s'].value = 0.3
    press(panels.tracking.track)
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 30.0)
    # the paper's path lies in the x-z plane: the waist is still
    waist = panels.tracking.joint_plots[0]
    lo, hi = waist.scales["deg"]["range"]
    assert hi - lo == pytest.approx(2.0) and lo < 0 < hi
    assert "does not move" in waist.title
    lo, hi = panels.tracking.joint_plots[2].scales["deg"]["range"]  # the elbow moves: its own span
    q = np.degrees(s.exp.result.q_ref[:, 2])
    assert lo <= q.min() and hi >= q.max() and hi - lo < 1.2 * np.ptp(q) + 1e-9
    panels.tracking.loop.value = True
    press(panels.tracking.play)
    assert wait(lambda: s.view.play_t > 0.1)
    press(panels.tracking.play)
    t, *_, cursor = waist.data
    assert t[~np.isnan(cursor)] == pytest.approx([s.view.play_t] * 2, abs=0.05)  # the time cursor


def test_the_learned_paths_coverage_is_said_in_words(tab: Tab) -> None:
    short_learning(tab)
    m = tab.session.exp.trajectory.metrics
    info = tab.panels.learning.trajectory_info.content
    cv = metrics.metric("waypoint_spacing_cv")
    assert f"| {cv.text} | {cv.number(m['waypoint_spacing_cv'])} |" in info
    dead = metrics.metric("dead_units")
    assert f"| {dead.text} | {m['dead_units']:.0f} |" in info
    assert "best match for no part of the path (of 100 neurons" in info
    press(tab.panels.learning.reset)
    assert tab.panels.learning.trajectory_info.content == ""


def test_every_configuration_field_has_a_widget(tab: Tab) -> None:
    """Each field of the sections a tab edits has its widget (a new field without one fails
    here); the motors are the arm's hardware, set in the TOML file's [motors] only."""
    from somik.config import LearningConfig, PathConfig, ReadoutConfig, TrackingConfig

    panels = tab.panels
    learning, tracking, path = panels.learning, panels.tracking, panels.path
    shown = {
        LearningConfig: {*learning.numbers, *learning.learning_options, "schedule"},
        ReadoutConfig: {"method", *learning.readout_options.handles},
        TrackingConfig: {*tracking.fields, "kp", "kd"},
        PathConfig: {"start", "end", *path.orientation_inputs},
    }
    for cls, names in shown.items():
        assert {f.name for f in dataclasses.fields(cls)} == names, cls.__name__
    assert learning.preset is not None and learning.readout is not None
    assert len(tracking.kp) == len(tracking.kd) == tab.session.exp.chain.n_joints


def test_the_controller_is_chosen_in_the_tracking_tab(tab: Tab) -> None:
    """Tracking > Experiment offers every controller; computed torque tracks, and choosing
    another controller marks the run on screen as old."""
    from somik.tracking import CONTROLLERS

    s, tracking = tab.session, tab.panels.tracking
    controller = tracking.fields["controller"]
    assert tuple(controller.options) == tuple(CONTROLLERS) and controller.value == "pd"
    short_learning(tab)
    controller.value = "computed-torque"
    assert s.exp.config.tracking.controller == "computed-torque"
    press(tracking.track)
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 60.0)
    assert s.exp.result.metrics["rms_error_deg"] < 10.0
    controller.value = "pd"
    assert s.exp.tracking_stale and "previous tracking settings" in tracking.metrics.content


def test_the_cli_prints_what_the_tab_shows_for_the_same_run(
    tab: Tab, capsys: pytest.CaptureFixture[str]
) -> None:
    """`somik track` learning the same lattice (seed, schedule, run length) prints every number
    of the tab's tracking table, with the same label and unit (the metric registry's)."""
    from somik.cli import run

    short_learning(tab)
    press(tab.panels.tracking.track)
    s = tab.session
    assert wait(lambda: s.exp.result is not None and not s.streams.tracker.busy, 60.0)
    table = tab.panels.tracking.metrics.content.splitlines()[2:]
    capsys.readouterr()
    assert run(["track", "--iterations", str(SHORT)]) == 0
    out = capsys.readouterr().out
    assert len(table) >= 8
    for line in table:
        heading, number = (cell.strip() for cell in line.strip("|").split("|"))
        m = next(m for m in metrics.view(metrics.TRACKING) if m.text == heading)
        assert f"  {m.label}: {number}{' ' + m.unit if m.unit else ''}" in out, line


def test_a_tab_says_which_server_it_runs_on(app: App) -> None:
    """The foot of the panel names the server's address and machine (no worker: one process)."""
    import socket

    probe = Probe(f"ws://127.0.0.1:{app.port}", timeout=60.0)
    try:
        found = probe.element(lambda p: "Server " in str(p.get("_markdown", "")), 30.0)
        text = probe.elements[found]["props"]["_markdown"]
        assert f"Server 127.0.0.1:{app.port} (machine {socket.gethostname()})" in text
        assert "worker" not in text
    finally:
        probe.close()
