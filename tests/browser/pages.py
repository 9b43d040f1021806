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
