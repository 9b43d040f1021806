"""``somik serve``: the browser app."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from somik.cli.flags import ROBOT, RobotOptions, build, effective_config, given, section
from somik.cli.options import option
from somik.config import ServeConfig, SomikConfig, load_config

LISTEN = section(ServeConfig)
"""``--host``, ``--port``, ``--workers``: :class:`~somik.config.ServeConfig`'s fields."""

ListenOptions = LISTEN.annotation


def serve(
    listen: ListenOptions = LISTEN.left_out,
    robot: RobotOptions = ROBOT.left_out,
    config: Annotated[Path | None, option("FILE.toml")] = None,
) -> int:
    """Open the browser app: drag the PTP points, watch the lattice learn, track the path.

    Args:
        config: somik TOML configuration every session starts from (the arm options replace
            its [robot] section's). Tabs are shown the URDF's file name, not where it is on
            this machine.
    """
    from somik.app.processes import serve as run
    from somik.app.viser_bridge import check

    where = build(LISTEN, listen)
    check(lecture=where.lecture)  # this viser has what somik reaches beyond its public API
    cfg = load_config(config) if config is not None else SomikConfig()
    run(effective_config(cfg, **given(robot=robot)), where)
    return 0
