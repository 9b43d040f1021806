"""The options the subcommands share: tyro markers whose metavars and help a person reads."""

from __future__ import annotations

import typing
from pathlib import Path
from typing import Annotated, Any

import tyro

from somik.arms import PUBLISHED_ARMS, RobotName
from somik.config import READOUT_METHODS
from somik.readout_methods import describe_text


def option(metavar: str) -> Any:
    """tyro marker of an option shown as ``metavar`` (words a person reads, not a type) whose
    default its help text names (tyro's own "(default: None)" would say nothing)."""
    return tyro.conf.arg(metavar=metavar, help_behavior_hint="")


def choices(literal: Any) -> str:
    """The metavar ``{a,b,c}`` of an option whose values are the ``Literal`` type ``literal``
    (the configuration's own list of choices, so the help lists what the check accepts)."""
    return "{" + ",".join(typing.get_args(literal)) + "}"


def readout_option(lead: str) -> Any:
    """tyro marker of ``--readout``: the registry's names as its metavar and, after ``lead``,
    what each readout does in its own docstring's words
    (:func:`somik.readout_methods.describe_text`), so that a new readout is described too."""
    return tyro.conf.arg(metavar="{" + ",".join(READOUT_METHODS) + "}",
                         help=f"{lead} {describe_text()}", help_behavior_hint="")


RobotOption = Annotated[RobotName | None, option("{" + ",".join(PUBLISHED_ARMS) + "}")]
"""``--robot NAME``: a published arm by name (the subcommands that load an arm)."""
ToolFrameOption = Annotated[str | None, option("LINK")]
"""``--tool-frame LINK``."""
PackagePathOption = Annotated[
    tuple[Path, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="DIR")
]
"""``--package-path DIR``, repeatable."""
