"""The server under the load of a classroom: kernels compiled once at start (a new tab compiles
nothing), many tabs learning at once each receive frames. Real server on port 0, real websocket
clients (:class:`somik.app.probe.Probe`). Nothing here is timed: the rates are in
``somik bench --only serving``."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator

import numba
import pytest

from somik.app import App
from somik.app.probe import open_tab
from somik.config import SomikConfig


def wait(predicate: Callable[[], bool], timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def compiled_signatures() -> dict[str, tuple[str, ...]]:
    """Every somik numba kernel (module.name) -> the signatures it has compiled so far."""
    out = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("somik"):
            continue
        for attr, value in vars(module).items():
            if isinstance(value, numba.core.registry.CPUDispatcher):
                out[f"{name}.{attr}"] = tuple(str(sig) for sig in value.signatures)
    return out


@pytest.fixture(scope="module")
def app() -> Iterator[App]:
    app = App(SomikConfig(), host="127.0.0.1", port=0)
    yield app
    app.stop()


def test_a_new_tab_compiles_nothing(app: App) -> None:
    """The warm-up at server start runs every kernel a tab uses with the tab's array types: a
    tab that opens, learns, reads out and tracks afterwards adds no numba signature (a
    read-only or strided array passed by a session would compile the kernel a second time)."""
    assert app.warm_up.done.wait(120.0) and app.warm_up.error is None
    before = compiled_signatures()
    assert len(before["somik.robot._fk_kernel"]) == 1
    assert len(before["somik._kernels.train_planar"]) == 1
    probe, session = open_tab(app)
    try:
        session.panels.iterations.value = 300
        session.panels.speed.value = 100
        session.panels.learn.value = True
        assert wait(lambda: session.engine.done and session.trajectory is not None)
        session.panels.track.value = True
        assert wait(lambda: session.result is not None)
        assert probe.count("/som/tips") > 1
    finally:
        probe.close()
    assert compiled_signatures() == before
