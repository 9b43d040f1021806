"""``somik serve``: the browser app."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import tyro

from somik.arms import with_robot
from somik.cli.options import PackagePathOption, RobotOption, ToolFrameOption, option
from somik.config import ServeConfig, SomikConfig, load_config


def serve(
    urdf: Annotated[Path | None, option("FILE.urdf")] = None,
    host: Annotated[str, tyro.conf.arg(metavar="ADDRESS")] = "127.0.0.1",
    port: Annotated[int, tyro.conf.arg(metavar="PORT")] = 8080,
    workers: Annotated[int | None, option("N")] = None,
    config: Annotated[Path | None, option("FILE.toml")] = None,
    robot: RobotOption = None,
    tool_frame: ToolFrameOption = None,
    package_path: PackagePathOption = (),
) -> int:
    """Open the browser app: drag the PTP points, watch the lattice learn, track the path.

    Args:
        urdf: URDF of a serial-chain arm (default: the bundled arm of the paper). Tabs are
            shown its file name, not where it is on this machine.
        host: Address to bind. 127.0.0.1 serves this machine only; any other address lets
            everyone who can reach it drive a session (a warning is printed).
        port: TCP port. If another program has it, serve stops with one line; 0 takes any
            free port (the address printed says which).
        workers: Processes that run the tabs (default: one per core this process may use).
            Each tab stays on one of them; 1 runs every tab in the server's own process. More
            than the cores is allowed, up to four per core, but no faster.
        config: somik TOML configuration every session starts from (--urdf overrides its
            [robot] urdf).
        robot: A published arm by name, with its tool frame (needs pip install
            'somik[robots]').
        tool_frame: Link whose origin is the tool point (needed where the URDF branches; the
            GUI offers the end links of a branched tree).
        package_path: Folder searched for the ROS packages of the URDF's meshes (also
            ROS_PACKAGE_PATH).
    """
    from somik.app.processes import serve as run

    listen = ServeConfig(host=host, port=port, workers=workers)
    cfg = load_config(config) if config is not None else SomikConfig()
    cfg = with_robot(
        cfg, urdf=urdf, name=robot, tool_frame=tool_frame, package_path=package_path
    )
    run(cfg, listen)
    return 0
