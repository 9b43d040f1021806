"""What every session of one server shares: the arm, loaded once, and what is drawn of it."""

from __future__ import annotations

from dataclasses import dataclass

from somik.arms import ArmSetup
from somik.config import SomikConfig

from .arm_drawing import ArmDrawing


def _shown_per_tab(message: str) -> None:
    """A message of loading the arm: not printed, each new tab shows the set-up's warnings."""


@dataclass(frozen=True)
class SharedArm:
    """The arm every session of a server starts from (read-only).

    Attributes:
        setup: The arm set-up (:class:`somik.arms.ArmSetup`, with its visual meshes): each
            session's experiment runs on it, or on one with another of its tool frames.
        drawing: What each tab draws of the URDF's meshes and poses on its own (None: nothing
            to draw, the scene shows a line skeleton of the chain).
    """

    setup: ArmSetup
    drawing: ArmDrawing | None

    @classmethod
    def load(cls, config: SomikConfig) -> SharedArm:
        """Load the arm of ``config.robot`` (the bundled arm when ``urdf`` is empty; a branched
        tree with no tool frame named takes its first end link, and says so).

        Raises:
            UrdfError: the URDF cannot be read as a serial chain.
        """
        setup = ArmSetup.load(config, meshes=True, first_end_link=True, warn=_shown_per_tab)
        drawing = None if setup.urdf_model is None else ArmDrawing.from_model(setup.urdf_model)
        return cls(setup, drawing)

    @property
    def config(self) -> SomikConfig:
        """The configuration the server started with, resolved (each session starts from it)."""
        return self.setup.config

    @property
    def warnings(self) -> tuple[str, ...]:
        """Messages about the URDF (meshes left out, the tool frame chosen), shown to each new
        session."""
        return self.setup.warnings
