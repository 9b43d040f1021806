"""The Path tab: the straight path's ends, its principal axis or the tool's orientation at the
ends, the tool frame (a branched arm), 3D mode and live re-learning."""

from __future__ import annotations

from typing import Any

from somik.experiment import Changed, Experiment

from ..view import Shown
from ..widgets import DEG_HUNDREDTHS, MM_TENTHS, Binder, rounded
from .controls import Controls


class PathTab:
    """The path's widgets (degrees here, radians in the experiment)."""

    def __init__(self, gui: Any, binder: Binder, ctl: Controls) -> None:
        self.ctl = ctl
        self.binder = binder
        exp = ctl.exp
        path = exp.config.path

        def path_field(name: str):
            def apply(value: Any) -> None:
                value = tuple(value) if isinstance(value, tuple | list) else value
                ctl.do(lambda e: e.set_path(**{name: value}))
            return apply

        def tool_rpy(which: str):
            def apply(value: Any) -> None:
                ctl.do(lambda e: e.set_tool_rpy(which, tuple(value)))
            return apply

        bind = binder.bind
        self.start = bind(gui.add_vector3(
            "Start (m)", path.start, step=0.001,
            hint="Start point P_s (x, y, z), m; or drag the start handle",
        ), path_field("start"), "Start")
        self.end = bind(gui.add_vector3(
            "End (m)", path.end, step=0.001,
            hint="Final point P_f (x, y, z), m; or drag the end handle",
        ), path_field("end"), "End")
        self.phi_start = bind(gui.add_number(
            "φ start (°)", path.phi_start_deg, step=1.0,
            hint="Principal axis at the start, degrees from vertical",
        ), path_field("phi_start_deg"), "φ start")
        self.phi_end = bind(gui.add_number(
            "φ end (°)", path.phi_end_deg, step=1.0,
            hint="Principal axis at the end, degrees from vertical",
        ), path_field("phi_end_deg"), "φ end")
        self.rpy_start = bind(gui.add_vector3(
            "Tool roll, pitch, yaw at start (°)", (0.0, 0.0, 0.0), step=0.1,
            hint="The tool's orientation at the start: roll, pitch, yaw in degrees (turn "
            "by roll about the world x axis, then pitch about y, then yaw about z); or turn "
            "the start handle. Along the path the tool turns at constant speed to the end's",
        ), tool_rpy("start"), "Tool at start")
        self.rpy_end = bind(gui.add_vector3(
            "Tool roll, pitch, yaw at end (°)", (0.0, 0.0, 0.0), step=0.1,
            hint="The tool's orientation at the end: roll, pitch, yaw in degrees (as at the "
            "start); or turn the end handle",
        ), tool_rpy("end"), "Tool at end")
        self.orientation_inputs = {
            "phi_start_deg": self.phi_start, "phi_end_deg": self.phi_end,
            "rpy_start_deg": self.rpy_start, "rpy_end_deg": self.rpy_end,
        }
        """The widget of each orientation field of the path; only those the arm model
        learns from are shown (:attr:`~somik.models.base.ArmModel.orientation_inputs`)."""
        self.tool_frame = None  # only for a branched tree: its end links
        if len(exp.arm.tool_frames) > 1:
            self.tool_frame = bind(gui.add_dropdown(
                "Tool frame", exp.arm.tool_frames, initial_value=exp.chain.tool_frame,
                hint="The link whose origin is the tool point that follows the path (the "
                "URDF's tree branches; each end link shown ends a chain of the same joints)",
            ), lambda v: ctl.do(lambda e: e.set_tool_frame(v)), "Tool frame")
        self.mode_3d = bind(gui.add_checkbox(
            "3D mode", False, hint="Move the handles freely in 3D (else in the arm plane)"
        ), ctl.set_mode_3d, "3D mode")
        self.live = bind(gui.add_checkbox(
            "Live re-learn", False,
            hint="While dragging, re-run the fast schedule and show the learned path",
        ), ctl.set_live_relearn, "Live re-learn")
        self.path_info = gui.add_markdown("")
        self.show(Changed.PATH, Shown.NOTHING, False)

    def show(self, changed: Changed, shown: Shown, streaming: bool) -> None:
        if not changed & (Changed.PATH | Changed.ARM):
            return
        exp = self.ctl.exp
        path = exp.config.path
        binder = self.binder
        binder.set(self.start, rounded(path.start, MM_TENTHS))
        binder.set(self.end, rounded(path.end, MM_TENTHS))
        binder.set(self.phi_start, rounded(path.phi_start_deg, DEG_HUNDREDTHS))
        binder.set(self.phi_end, rounded(path.phi_end_deg, DEG_HUNDREDTHS))
        if self.tool_frame is not None:
            binder.set(self.tool_frame, exp.chain.tool_frame)
        self._show_orientation_inputs(exp)
        self.path_info.content = path_info(exp)

    def _show_orientation_inputs(self, exp: Experiment) -> None:
        """Show the path's orientation widgets the arm model learns from, the others hidden,
        and the tool's roll, pitch, yaw at the ends (the kept orientation's until one is set)."""
        inputs = exp.path_model().orientation_inputs
        for name, handle in self.orientation_inputs.items():
            if handle.visible != (name in inputs):
                handle.visible = name in inputs
        rpy = exp.tool_rpy_deg()
        if rpy is not None:
            for handle, angles in zip((self.rpy_start, self.rpy_end), rpy, strict=True):
                shown = rounded(angles, DEG_HUNDREDTHS)
                if handle.value != shown:
                    self.binder.set(handle, shown)


def path_info(exp: Experiment) -> str:
    """The path's length and reach, in words."""
    lines = [f"Length **{exp.path.length:.3f} m**"]
    unreachable = exp.path_unreachable()
    if len(unreachable):
        lines.append(
            f"⚠ {len(unreachable)} path point(s) out of reach (dark-red squares): the arm "
            "gets as close as it can"
        )
    else:
        lines.append("Whole path within reach")
    if exp.tool_rpy_deg() is not None and not exp.config.path.has_orientation:
        lines.append("Tool orientation: the one it has on reaching the start from the home "
                     "pose, kept along the path (type or turn a handle to set it)")
    return "  \n".join(lines)
