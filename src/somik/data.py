"""Where the bundled arm (URDF and meshes) lives, installed or in a source checkout.

In a source checkout (editable install) the files are read from the repository's ``urdf/`` and
``assets/`` folders, which are the source of truth; a wheel carries a copy of both under
``somik/_data/`` (see ``pyproject.toml``). The URDF names its meshes ``package://somik/assets/...``
and :func:`data_root` is what ``package://somik/`` resolves to.
"""

from __future__ import annotations

from pathlib import Path

BUNDLED_URDF_NAME = "somik_arm.urdf"


def data_root() -> Path:
    """The folder holding ``urdf/`` and ``assets/`` (installed copy first, then the checkout)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "_data", here.parents[1]):
        if (candidate / "urdf" / BUNDLED_URDF_NAME).is_file():
            return candidate
    raise FileNotFoundError(
        f"the bundled arm {BUNDLED_URDF_NAME} is missing from {here / '_data'} "
        f"and from {here.parents[1]}"
    )


def bundled_urdf() -> Path:
    """Path of the paper's RRRR arm (``urdf/somik_arm.urdf``)."""
    return data_root() / "urdf" / BUNDLED_URDF_NAME
