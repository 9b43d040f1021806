"""What the browser tests read off a page: waiting for the server's side, and how much two
screenshots differ."""

from __future__ import annotations

import io
from collections.abc import Callable

import numpy as np

from somik.app.probe import wait_until


def wait(predicate: Callable[[], bool], timeout: float = 20.0) -> bool:
    return wait_until(predicate, timeout)


def pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def changed_fraction(a: bytes, b: bytes) -> float:
    """Fraction of pixels that differ noticeably between two screenshots."""
    pa, pb = pixels(a), pixels(b)
    return float(np.mean(np.abs(pa - pb).max(axis=-1) > 24))


def drawn_rows(png: bytes, right_px: int, corner_px: int = 110) -> tuple[int, int, int]:
    """The first and the last row of a view (a screenshot of the 3D canvas) holding a drawn
    pixel (one at least 60 levels darker than white in some channel, the background's
    colour), left of ``right_px`` (the panel's edge) and outside the ``corner_px`` square at
    the bottom left (viser's axes gizmo), and the view's height: ``(first, last, height)``
    (first > last when nothing is drawn)."""
    p = pixels(png)
    height = p.shape[0]
    drawn = (255 - p[:, :right_px]).max(axis=-1) > 60
    drawn[height - corner_px:, :corner_px] = False
    rows = np.flatnonzero(drawn.any(axis=1))
    return (int(rows[0]), int(rows[-1]), height) if len(rows) else (height, -1, height)


def filled_height(png: bytes, right_px: int) -> float:
    """Share of a view's height between its first and last drawn rows (:func:`drawn_rows`)."""
    first, last, height = drawn_rows(png, right_px)
    return max(0, last - first + 1) / height
