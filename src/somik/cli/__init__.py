"""The ``somik`` command: tyro subcommands, one module each under ``somik.cli``.

Every subcommand turns a :class:`~somik.errors.SomikError` (bad input) into one line on stderr,
``somik: error: <message>``, and exit status 2, never a traceback. tyro's own parse errors also
exit with status 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import tyro

from somik.errors import SomikError

DESCRIPTION = (
    "somik: inverse kinematics of a robot arm by a Kohonen self-organising map "
    "(learn a PTP path, read out a joint trajectory, track it under PD control, or serve the app)"
)


def _subcommands() -> dict[str, Callable[..., Any]]:
    """Subcommand name -> function; tyro builds each one's options from its signature."""
    from somik.cli.bench import bench
    from somik.cli.figures import figures
    from somik.cli.learn import learn
    from somik.cli.serve import serve
    from somik.cli.track import track

    commands: dict[str, Callable[..., Any]] = {
        "bench": bench, "figures": figures, "learn": learn, "serve": serve, "track": track
    }
    return commands


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``somik`` console script and of ``python -m somik``."""
    try:
        result = tyro.extras.subcommand_cli_from_dict(
            _subcommands(), prog="somik", args=argv, description=DESCRIPTION
        )
    except SomikError as exc:
        print(f"somik: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        print("somik: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    if isinstance(result, int) and result != 0:
        raise SystemExit(result)
