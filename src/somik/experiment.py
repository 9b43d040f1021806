"""One experiment, headless: the arm, the path, the lattice and its timeline, the learned
trajectory, the tracking run, and the rules that keep them consistent.

An :class:`Experiment` is what a browser tab works on, without a browser: every command (set the
path, the tool frame or orientation, the learning, a preset, the readout, the tracking settings,
the gains, load a config, learn a slice, read out, accept a tracking run) changes the state and
returns the :class:`Changed` flags that say what a view must show again. Every "nothing stale"
rule is decided here once:

- a new path, lattice, schedule, seed or loaded configuration starts a new lattice (at the seed's
  initial lattice) and drops the learned trajectory;
- a new trajectory, or none, drops a tracking run simulated from another one (its trail, ghost,
  metrics and plots go until the next Track);
- a changed tracking setting or gain marks the tracking run on screen stale (its numbers are for
  the old settings) until the next Track;
- a tracking run finished for a trajectory that has since changed is dropped.

Nothing here imports viser; the browser app (:mod:`somik.app`) owns one Experiment per tab,
calls its commands from widgets and streams, and draws what the flags name. Not thread-safe:
the caller holds one lock around each command. Angles are radians; degrees appear only in the
path's ``*_deg`` fields.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from somik.config import (
    DERIVED,
    MAX_CONFIG_BYTES,
    LearningConfig,
    PathConfig,
    SomikConfig,
    is_derived,
    loads_config,
    per_joint,
)
from somik.errors import ConfigError, Stopped
from somik.models import ArmModel
from somik.orientation import matrix_to_rpy_deg, quaternion_to_matrix, rotation_error_angle
from somik.path import PtpPath
from somik.readout import Trajectory, read_out
from somik.schedule import PRESETS, apply_preset
from somik.som import Snapshot, SomEngine
from somik.status import status_line
from somik.timeline import Timeline
from somik.tracking import TrackingResult, check_drive, check_limits, resolve_drive, simulate


class Changed(enum.Flag):
    """What a command changed, for a view to show again."""

    NOTHING = 0
    ARM = enum.auto()
    """The arm: another tool frame (the chain, the tool frames offered)."""
    PATH = enum.auto()
    """The path (its line, handles, axis arrows, reach marks and workspace)."""
    LATTICE = enum.auto()
    """The live lattice (a new engine or timeline, or a snapshot)."""
    TRAJECTORY = enum.auto()
    """The learned trajectory (a new one, or none)."""
    TRACKING = enum.auto()
    """The tracking run (a new one, or none)."""
    TRACKING_STALE = enum.auto()
    """The tracking run on screen was simulated with other tracking settings."""
    LEARNING_SETTINGS = enum.auto()
    """The learning or readout configuration (its widgets show it again)."""
    TRACKING_SETTINGS = enum.auto()
    """The tracking configuration or the gains (their widgets show them again)."""
    STATUS = enum.auto()
    """The status line."""

    SETTINGS = LEARNING_SETTINGS | TRACKING_SETTINGS
    EVERYTHING = (ARM | PATH | LATTICE | TRAJECTORY | TRACKING | LEARNING_SETTINGS
                  | TRACKING_SETTINGS | STATUS)


class Arm(Protocol):
    """The arm an experiment runs on (:class:`somik.arms.ArmSetup`)."""

    config: SomikConfig
    chain: Any
    tool_frames: tuple[str, ...]
    drawing_plane: Any

    def model(self, path: PtpPath | None, learning: LearningConfig) -> ArmModel: ...
    def with_tool_frame(self, tool_frame: str) -> Arm: ...


class Experiment:
    """The state of one experiment and its commands (each returns :class:`Changed`).

    Args:
        arm: The arm (and the configuration the experiment starts from, ``arm.config``).
        timeline_frames: Most snapshots a learning run's timeline keeps.
        timeline_bytes: Most bytes of lattice snapshots a timeline keeps.
        cancelled: Asked between the parts of long computations (a readout of a large lattice,
            a first measurement): True ends them (a closed tab), the state kept as it was.
    """

    def __init__(
        self, arm: Arm, *, timeline_frames: int = 400, timeline_bytes: float = 64e6,
        cancelled: Callable[[], bool] = lambda: False,
    ) -> None:
        self.arm = arm
        self.config: SomikConfig = arm.config
        self.path = PtpPath.from_config(self.config.path)
        self.timeline_frames = timeline_frames
        self.timeline_bytes = timeline_bytes
        self.cancelled = cancelled
        self.engine: SomEngine | None = None
        self.timeline: Timeline | None = None
        self.snapshot: Snapshot | None = None
        """The live lattice (the engine's last snapshot drawn)."""
        self.trajectory: Trajectory | None = None
        """The learned trajectory read out of the live lattice (None: not read out yet)."""
        self.result: TrackingResult | None = None
        """The tracking run (None: no run for the trajectory on screen)."""
        self.tracked: Trajectory | None = None
        """The trajectory :attr:`result` was simulated from."""
        self.tracking_stale = False
        """:attr:`result` was simulated with other tracking settings than the current."""
        self._readout_at: tuple[tuple[Any, ...], Trajectory] | None = None
        self.new_lattice_cause = ""
        """Why the lattice was started again, in words ("path changed"; empty: the first)."""
        self.live_relearn = False
        """A changed path keeps the lattice until a live re-learn replaces it (else a path
        change starts a new lattice at once)."""
        self.notes: list[tuple[str, str]] = []
        """Messages for the user the last commands left (title, text); the caller takes them."""
        self._limits_told = ""
        self.new_run()

    @property
    def chain(self) -> Any:
        return self.arm.chain

    # -- the rules ------------------------------------------------------------------------------

    def new_run(self) -> Changed:
        """A fresh engine for the current configuration at the seed's initial lattice, with a
        new timeline; the learned trajectory dropped."""
        self.engine = self._engine(self.config.learning)
        self.timeline = self._new_timeline(self.engine, self.cancelled)
        self.snapshot = self.timeline.frame(0)
        return Changed.LATTICE | self.set_trajectory(None)

    def set_trajectory(self, trajectory: Trajectory | None) -> Changed:
        """Make ``trajectory`` the learned one; a tracking run of another is dropped."""
        self.trajectory = trajectory
        changed = Changed.TRAJECTORY | Changed.PATH  # the reach marks follow the readout
        if self.result is not None and self.tracked is not trajectory:
            changed |= self.clear_tracking()
        return changed

    def clear_tracking(self) -> Changed:
        """Forget the tracking run (until the next Track)."""
        self.result = None
        self.tracked = None
        self.tracking_stale = False
        return Changed.TRACKING

    def _engine(self, learning: LearningConfig) -> SomEngine:
        """An engine learning the current path with ``learning``, on the arm's model for it."""
        return SomEngine(self.chain, self.path, learning,
                         model=self.arm.model(self.path, learning))

    def _new_timeline(
        self, engine: SomEngine, should_stop: Callable[[], bool] | None = None
    ) -> Timeline:
        return Timeline(engine, self.timeline_frames, self.timeline_bytes, should_stop)

    def _check(self, config: SomikConfig) -> SomikConfig:
        check_drive(self.chain, config.tracking, config.motors)
        return config

    @property
    def status(self) -> str:
        """The status line with no view activity (:func:`somik.status.status_line`)."""
        return status_line(self)

    def started_again(self, cause: str) -> Changed:
        """Say why the lattice was started again (the status line shows it until it learns)."""
        self.new_lattice_cause = cause
        return Changed.STATUS

    # -- the path -------------------------------------------------------------------------------

    def set_tool_frame(self, tool_frame: str) -> Changed:
        """Make another end link of a branched tree the tool point (one of
        ``arm.tool_frames``): a new lattice; a path still at the arm's default becomes the new
        tool point's default path.

        Raises:
            ConfigError: ``tool_frame`` is not one of the arm's tool frames.
        """
        if tool_frame == self.chain.tool_frame:
            return Changed.NOTHING
        arm = self.arm.with_tool_frame(tool_frame, warn=lambda m: self.notes.append(("Path", m)))
        at_default = self.config.path == self.arm.config.path
        self.arm = arm
        path_cfg = arm.config.path if at_default else self.config.path
        self.config = replace(self.config, robot=arm.config.robot, path=path_cfg)
        self.path = PtpPath.from_config(path_cfg)
        changed = Changed.ARM | Changed.PATH | self.new_run()
        return changed | self.started_again(f"tool frame {tool_frame}")

    def set_path(self, **changes: Any) -> Changed:
        """Change the path (``start``, ``end`` (3,) m, ``phi_start_deg``, ``phi_end_deg``,
        ``rpy_start_deg``, ``rpy_end_deg``); a new lattice.

        Raises:
            ConfigError: a value out of range (the path kept).
        """
        return self.set_path_config(replace(self.config.path, **changes))

    def set_path_config(self, path_cfg: PathConfig) -> Changed:
        """Make ``path_cfg`` the path (validated first): a new lattice, or under
        :attr:`live_relearn` the lattice kept for the re-learn to replace; the learned
        trajectory is dropped either way."""
        path = PtpPath.from_config(path_cfg)  # ConfigError before anything changes
        if path_cfg == self.config.path:
            return Changed.NOTHING
        self.config = replace(self.config, path=path_cfg)
        self.path = path
        if self.live_relearn:
            return Changed.PATH | self.set_trajectory(None)
        return Changed.PATH | self.new_run() | self.started_again("path changed")

    def path_model(self) -> ArmModel:
        """The arm model that learns the current path."""
        engine = self.engine
        if engine is not None and engine.path is self.path:
            return engine.model
        return self.arm.model(self.path, self.config.learning)

    def path_orientation(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The tool orientation the arm model learns at the path's start and end, two (3, 3)
        rotations (world frame), or None for a model that learns none."""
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

    def with_tool_rpy(
        self, path_cfg: PathConfig, which: str, rpy_deg: tuple[float, float, float]
    ) -> PathConfig:
        """``path_cfg`` with the tool's roll, pitch, yaw at end ``which`` (``start`` or
        ``end``) set to ``rpy_deg``; the other end keeps the orientation it has."""
        rpy = self.tool_rpy_deg()
        if rpy is None:
            raise ConfigError("this arm learns no tool orientation (its path has none)")
        both = list(rpy)
        both[0 if which == "start" else 1] = tuple(rpy_deg)
        return replace(path_cfg, rpy_start_deg=both[0], rpy_end_deg=both[1])

    def set_tool_rpy(self, which: str, rpy_deg: tuple[float, float, float]) -> Changed:
        """The tool's roll, pitch, yaw (degrees) at the path's ``start`` or ``end``."""
        return self.set_path_config(self.with_tool_rpy(self.config.path, which, rpy_deg))

    def dragged(
        self, which: str, p_world: np.ndarray, wxyz: np.ndarray | None, in_plane: bool
    ) -> PathConfig:
        """The path with handle ``which`` (``start`` or ``end``) moved to ``p_world (3,)`` and
        turned to ``wxyz`` (the handle's quaternion (w, x, y, z); used where the model learns
        the tool's orientation and the turn is new); ``in_plane``: projected onto the arm
        plane of the path first. Nothing changes.

        Raises:
            ConfigError: not 3 finite numbers within range.
        """
        replace(self.config.path, **{which: tuple(float(v) for v in p_world)})  # the rules
        if in_plane:
            p_world = self.into_arm_plane(p_world)
        path_cfg = replace(self.config.path, **{which: tuple(float(v) for v in p_world)})
        ends = self.path_orientation()
        if ends is None or wxyz is None or wxyz.shape != (4,) or not np.all(np.isfinite(wxyz)):
            return path_cfg
        R = quaternion_to_matrix(np.roll(wxyz, -1))  # (x, y, z, w)
        if rotation_error_angle(R, ends[0 if which == "start" else 1]) < 1e-6:
            return path_cfg
        return self.with_tool_rpy(path_cfg, which, tuple(float(a) for a in matrix_to_rpy_deg(R)))

    # the drawing plane of the arm (its arm plane, or the world's x-z plane)

    @property
    def plane(self) -> Any:
        """The plane the path, its handles and the workspace are drawn in
        (:meth:`~somik.models.base.ArmModel.drawing_plane` of the arm's model)."""
        return self.arm.drawing_plane

    def azimuth(self) -> float:
        """The waist angle facing the path (the arm plane it lies in), rad."""
        return self.plane.path_azimuth(self.path)

    def into_arm_plane(self, p_world: np.ndarray) -> np.ndarray:
        """``p_world (3,)`` projected onto the drawing plane of the path (a free handle: as it
        is)."""
        return self.plane.into_plane(p_world, self.azimuth())

    def axis_direction(self, phi: float) -> np.ndarray:
        """World unit vector of the principal axis ``phi`` (rad from vertical) in the path's
        drawing plane."""
        return self.plane.axis_direction(phi, self.azimuth())

    def outline_world(self) -> np.ndarray | None:
        """Segments (S, 2, 3) of the workspace outline in the path's plane, or None."""
        return self.plane.outline_world(self.azimuth())

    def has_arm_plane(self) -> bool:
        """Whether the handles move in an arm plane (else freely in 3D)."""
        return self.plane.holds_handles

    def path_unreachable(self) -> np.ndarray:
        """Path points out of reach, (U, 3): the readout's flags once there is a trajectory,
        else the workspace outline's verdict on 101 evenly spaced points."""
        if self.trajectory is not None:
            bad = ~np.asarray(self.trajectory.reachable, dtype=bool)
            if not bad.any():
                return np.zeros((0, 3))
            return self.path.point(np.asarray(self.trajectory.s)[bad])
        p = self.path.point(self.path.samples(101))
        return p[self.plane.outside_workspace(p)]

    # -- learning and readout settings ----------------------------------------------------------

    def set_learning(self, **changes: Any) -> Changed:
        """Change the lattice or schedule (fields of LearningConfig); a new lattice."""
        learning = replace(self.config.learning, **changes)  # validates: ConfigError
        if learning == self.config.learning:
            return Changed.NOTHING
        self.config = replace(self.config, learning=learning)
        return (Changed.LEARNING_SETTINGS | self.new_run()
                | self.started_again("lattice changed"))

    def apply_preset(self, name: str) -> Changed:
        """Use a named preset (:func:`somik.schedule.apply_preset`: its schedule, run length
        and sample order)."""
        if name not in PRESETS:
            raise ConfigError(f"schedule preset must be one of {', '.join(PRESETS)}; got {name!r}")
        learning = apply_preset(self.config.learning, name)
        fields = dataclasses.fields(learning)
        return Changed.LEARNING_SETTINGS | self.set_learning(
            **{f.name: getattr(learning, f.name) for f in fields})

    def set_readout(self, **changes: Any) -> Changed:
        """Change the readout (fields of ReadoutConfig); the lattice is read out again."""
        readout = replace(self.config.readout, **changes)
        if readout == self.config.readout:
            return Changed.NOTHING
        self.config = replace(self.config, readout=readout)
        changed = Changed.LEARNING_SETTINGS
        if self.trajectory is not None:
            changed |= self.read_out()
        return changed

    # -- tracking settings ----------------------------------------------------------------------

    def set_tracking(self, **changes: Any) -> Changed:
        """Change the tracking experiment (fields of TrackingConfig): a tracking run on screen
        becomes stale."""
        tracking = replace(self.config.tracking, **changes)
        self._check(replace(self.config, tracking=tracking))
        if tracking == self.config.tracking:
            return Changed.NOTHING
        self.config = replace(self.config, tracking=tracking)
        changed = Changed.TRACKING_SETTINGS
        if self.result is not None and not self.tracking_stale:
            self.tracking_stale = True
            changed |= Changed.TRACKING_STALE
        return changed

    def set_gain(self, kind: str, joint: int, value: float) -> Changed:
        """Set ``kp`` or ``kd`` of one joint (N m/rad, N m s/rad) by hand; the other joints keep
        the gains they have now."""
        if kind not in ("kp", "kd"):
            raise ConfigError(f"gain must be kp or kd, got {kind!r}")
        current = getattr(self.config.tracking, kind)
        gains = list(
            getattr(self.gains(), kind) if is_derived(current)
            else per_joint(f"tracking.{kind}", current, self.chain.n_joints)
        )
        gains[joint] = value
        return self.set_tracking(**{kind: tuple(float(g) for g in gains)})

    def set_gains_from_arm(self, on: bool) -> Changed:
        """Leave Kp and Kd to the arm (on), or keep the values they have now as set values."""
        if on:
            return self.set_tracking(kp=DERIVED, kd=DERIVED)
        drive = self.gains()
        return self.set_tracking(kp=tuple(map(float, drive.kp)), kd=tuple(map(float, drive.kd)))

    def gains_from_arm(self) -> bool:
        """Whether Kp and Kd are both left to the arm."""
        tracking = self.config.tracking
        return is_derived(tracking.kp) and is_derived(tracking.kd)

    def gains(self) -> Any:
        """The drive (:class:`somik.tracking.Drive`: motors, ``kp``, ``kd`` per joint) the next
        run uses: values left to the arm resolved along the current trajectory (at the arm's
        zero pose, within its limits, before there is one)."""
        chain, trajectory = self.chain, self.trajectory
        q = (
            np.asarray(trajectory.q, dtype=float) if trajectory is not None
            else np.clip(np.zeros((1, chain.n_joints)), chain.lower, chain.upper)
        )
        return resolve_drive(chain, q, self.config.tracking, self.config.motors)

    # -- configuration files --------------------------------------------------------------------

    def shown_config(self) -> SomikConfig:
        """The configuration as a user sees it: the URDF by file name, not its path."""
        robot = self.config.robot
        if not robot.urdf:
            return self.config
        return replace(self.config, robot=replace(robot, urdf=Path(robot.urdf).name))

    def load_config(self, name: str, content: bytes) -> Changed:
        """Load an uploaded TOML config (parsed in memory, at most MAX_CONFIG_BYTES). The arm
        stays: an uploaded ``[robot]`` section is ignored (and a note says so)."""
        if len(content) > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"config {name!r} is {len(content)} bytes; at most {MAX_CONFIG_BYTES} are read"
            )
        try:
            text = content.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(f"config {name!r} is not UTF-8 text") from None
        uploaded = loads_config(text)
        ignored = uploaded.robot not in (self.config.robot, self.shown_config().robot)
        changed = self.use_config(uploaded)
        self.started_again(f"loaded {name}")
        if ignored:
            self.notes.append(
                ("Config", "its [robot] section was ignored: the arm is set by the server"))
        return changed

    def use_config(self, config: SomikConfig) -> Changed:
        """Make ``config`` the configuration (its ``[robot]`` section aside: the arm stays): a
        new lattice. A value the drive refuses is a ConfigError, nothing changed."""
        config = self._check(replace(config, robot=self.config.robot))
        path = PtpPath.from_config(config.path)
        self.config, self.path = config, path
        return Changed.EVERYTHING & ~Changed.ARM | self.new_run()

    # -- learning -------------------------------------------------------------------------------

    def learn(self, restart: bool = False) -> Changed:
        """Get ready to learn: from the seed's initial lattice (``restart``, a finished or an
        unstarted run), else on from where the lattice is (after Pause or Step)."""
        engine = self.engine
        if restart or engine is None or engine.done or engine.iteration == 0:
            changed = self.new_run()
        else:
            changed = self.set_trajectory(None)
        return changed | Changed.LATTICE | Changed.STATUS

    def learn_slice(
        self, n: int, should_stop: Callable[[], bool] | None = None, *, draw: bool = True,
        measure: bool = True,
    ) -> Changed:
        """Learn ``n`` more iterations (``should_stop`` asked between the engine's slices); a
        new snapshot when ``draw`` (its lattice metrics when ``measure``); at the end of the run
        the lattice is read out."""
        engine, timeline = self.engine, self.timeline
        assert engine is not None and timeline is not None
        timeline.advance(n, should_stop=should_stop, snapshot=False)
        done = engine.done
        changed = Changed.NOTHING
        if draw or done:
            self.snapshot = engine.snapshot(metrics=measure or done, should_stop=should_stop)
            changed |= Changed.LATTICE
        if done:
            changed |= self.read_out() | Changed.STATUS
        return changed

    def pause(self) -> Changed:
        """Learning stopped part-way: the lattice as it is, read out (Track can use it)."""
        engine = self.engine
        if engine is None or not 0 < engine.iteration < engine.total:
            return Changed.NOTHING
        if self.snapshot is None or self.snapshot.iteration != engine.iteration:
            self.snapshot = engine.snapshot()
        return Changed.STATUS | Changed.LATTICE | self.read_out()

    def step(self) -> Changed:
        """One learning iteration."""
        engine, timeline = self.engine, self.timeline
        assert engine is not None and timeline is not None
        if engine.done:
            self.notes.append(("Step", "learning is complete: Reset or Learn to start again"))
            return Changed.NOTHING
        self.snapshot = timeline.advance(1)
        changed = Changed.LATTICE | Changed.STATUS
        if engine.done:
            changed |= self.read_out()
        return changed

    def reset(self) -> Changed:
        """Back to the seed's initial lattice (a new, empty timeline)."""
        assert self.engine is not None
        self.engine.reset()
        self.timeline = self._new_timeline(self.engine)
        self.snapshot = self.timeline.frame(0)
        return (Changed.LATTICE | self.set_trajectory(None)
                | self.started_again("reset"))

    def relearn(
        self, learning: LearningConfig, *, keep_frames: bool = True,
        should_stop: Callable[[], bool] | None = None,
    ) -> Changed:
        """Learn ``learning`` (the configuration's lattice and seed, perhaps a shorter
        schedule) on the current path at once and read it out: a live re-learn. The whole run
        is recorded in the timeline when ``keep_frames``, else its first and last frames only.
        Stopped part-way, the lattice as it is is read out."""
        engine = self.engine = self._engine(learning)
        self.timeline = self._new_timeline(engine, should_stop)
        if keep_frames:
            self.snapshot = self.timeline.run(should_stop=should_stop)
        else:
            self.snapshot = engine.run(should_stop=should_stop)
            self.timeline.observe(self.snapshot)
        changed = Changed.LATTICE | Changed.STATUS
        if not engine.done and self.cancelled():
            return changed
        return changed | self.read_out()

    def live_learning(self, dragging: bool) -> LearningConfig:
        """The schedule of a live re-learn: while a handle is being dragged, the ``fast``
        preset (same lattice and seed) unless the current run is shorter, so that the learned
        path follows the handle; on release, and for a typed change, the current schedule in
        full, so the path left on screen is the one Learn would give."""
        learning = self.config.learning
        fast = PRESETS["fast"].phases
        if dragging and learning.iterations > fast[-1].until:
            return replace(learning, schedule=fast, iterations=fast[-1].until)
        return learning

    def read_out(self) -> Changed:
        """Read the live lattice out as the learned trajectory. A readout of a large lattice
        stops when :attr:`cancelled` says so, the last trajectory kept."""
        try:
            trajectory = read_out(self.snapshot, self.chain, self.path, self.config.readout,
                                  should_stop=self.cancelled)
        except Stopped:
            return Changed.NOTHING
        return self.set_trajectory(trajectory)

    def readout_at(self, iteration: float) -> Trajectory | None:
        """The readout of the recorded lattice in force at ``iteration`` (the learned
        trajectory for the live lattice; the last one asked for is kept). None: nothing
        recorded, or the readout was stopped (:attr:`cancelled`)."""
        timeline = self.timeline
        if timeline is None:
            return None
        frame = timeline.at(iteration)
        if self.snapshot is not None and frame.iteration >= self.snapshot.iteration:
            return self.trajectory
        key = (frame, self.path, self.config.readout)
        kept = self._readout_at
        if kept is None or any(a is not b for a, b in zip(kept[0], key, strict=True)):
            try:
                trajectory = read_out(frame, self.chain, self.path, self.config.readout,
                                      should_stop=self.cancelled)
            except Stopped:
                return None
            self._readout_at = key, trajectory
        return self._readout_at[1]

    # -- tracking -------------------------------------------------------------------------------

    def ready_to_track(self) -> Trajectory:
        """The trajectory Track simulates: the learned one (the lattice as it is, read out,
        when there is none yet)."""
        if self.trajectory is None:
            self.read_out()
        if self.trajectory is None:
            raise Stopped("the readout was stopped")
        return self.trajectory

    def simulate(
        self, trajectory: Trajectory, should_stop: Callable[[], bool] | None = None
    ) -> TrackingResult:
        """Simulate tracking ``trajectory`` with the current settings (nothing changes; needs
        no lock once its inputs are taken: the configuration is immutable)."""
        config = self.config
        line = np.stack([self.path.p_world_start, self.path.p_world_end])
        return simulate(self.chain, trajectory, config.tracking, config.motors,
                        p_world_line=line, should_stop=should_stop)

    def accept_tracking(self, result: TrackingResult, trajectory: Trajectory) -> Changed:
        """A simulation of ``trajectory`` finished: its run becomes the one on screen, unless
        the learned trajectory has changed meanwhile (then it is dropped)."""
        if self.trajectory is not trajectory:
            self.notes.append(
                ("Track", "tracking dropped: the learned path changed meanwhile; press Track"))
            return Changed.STATUS
        self.result = result
        self.tracked = trajectory
        self.tracking_stale = False
        beyond = check_limits(self.chain, trajectory.s, trajectory.q, result.qd_ref,
                              self.config.tracking, self.config.motors).words(
            "Duration (s) on the Tracking tab")
        if beyond and beyond != self._limits_told:  # said once, not at every Track
            self.notes.append(("Track", beyond))
        self._limits_told = beyond
        return Changed.TRACKING | Changed.STATUS

    def close(self) -> None:
        """Drop the arrays (the tab closed)."""
        self.engine = self.timeline = self.snapshot = self._readout_at = None
        self.trajectory = self.result = self.tracked = None

    def tracking_stopped(self) -> Changed:
        """A simulation was stopped by Pause: its partial run is dropped."""
        return Changed.STATUS
