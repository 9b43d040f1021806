"""The options the subcommands share: tyro markers whose metavars and help a person reads."""

from __future__ import annotations

from typing import Any

import tyro


def option(metavar: str) -> Any:
    """tyro marker of an option shown as ``metavar`` (words a person reads, not a type) whose
    default its help text names (tyro's own "(default: None)" would say nothing)."""
    return tyro.conf.arg(metavar=metavar, help_behavior_hint="")
