"""What every session of one server shares: the arm, loaded once."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from somik.config import PathConfig, SomikConfig
from somik.errors import ConfigError
from somik.models import model_for
from somik.models.plane import ArmPlane
from somik.path import PtpPath
from somik.robot import DEFAULT_TOOL_FRAME, Chain, end_links, load_urdf_model

from .arm_drawing import ArmDrawing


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

