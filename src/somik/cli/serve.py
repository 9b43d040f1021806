"""``somik serve``: the browser app."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from somik.config import SomikConfig, load_config


def serve(
    urdf: Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    config: Path | None = None,
) -> int:
    """Open the browser app: drag the PTP points, watch the lattice learn, track the path.

    Args:
        urdf: URDF of a serial-chain arm (default: the bundled arm of the paper).
        host: Address to bind. 127.0.0.1 serves this machine only; any other address lets
            everyone who can reach it drive a session (a warning is printed).
        port: TCP port.
        config: TOML configuration every session starts from (``--urdf`` overrides its
            ``[robot] urdf``).
    """
    from somik.app import serve as run

    if not 0 <= port <= 65535:
        from somik.errors import ConfigError

        raise ConfigError(f"--port must be in [0, 65535], got {port}")
    cfg = load_config(config) if config is not None else SomikConfig()
    if urdf is not None:
        cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, urdf=str(urdf)))
    run(cfg, host=host, port=port)
    return 0
