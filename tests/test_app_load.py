"""The server under the load of a classroom: kernels compiled once at start (a new tab compiles
nothing), many tabs learning at once each receive frames. Real server on port 0, real websocket
clients (:class:`somik.app.probe.Probe`). Nothing here is timed: the rates are in
``somik bench --only serving``."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator

import pytest

from somik.app import App
from somik.config import SomikConfig


def wait(predicate: Callable[[], bool], timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


_FRESH_SERVER = """
import json, sys, time
import numba
from somik.app import App
from somik.app.probe import open_tab
from somik.config import SomikConfig


def signatures():
    out = {}
    for name, module in list(sys.modules.items()):
        if name.startswith("somik"):
            for attr, value in vars(module).items():
                if isinstance(value, numba.core.registry.CPUDispatcher):
                    out[name + "." + attr] = [str(sig) for sig in value.signatures]
    return out


def wait(predicate, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)


app = App(SomikConfig(), host="127.0.0.1", port=0)
app.warm_up.done.wait(300.0)
before = signatures()
probe, session = open_tab(app)
session.panels.iterations.value = 300
session.panels.speed.value = 100
session.panels.learn.value = True
wait(lambda: session.engine.done and session.trajectory is not None)
session.panels.track.value = True
wait(lambda: session.result is not None)
frames = probe.count("/som/tips")
tracked = session.result is not None
probe.close()
app.stop()
print(json.dumps({"error": repr(app.warm_up.error), "before": before, "after": signatures(),
                  "frames": frames, "tracked": tracked}))
"""


def test_a_new_tab_compiles_nothing() -> None:
    """In a fresh server process, the warm-up at start runs every kernel a tab uses with the
    tab's array types: a tab that opens, learns, reads out and tracks afterwards adds no numba
    signature (a read-only or strided array passed by a session used to compile
    ``_fk_kernel`` a second time when the first tab opened)."""
    out = subprocess.run(
        [sys.executable, "-c", _FRESH_SERVER], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["error"] == "None"
    assert result["frames"] > 1 and result["tracked"]
    before, after = result["before"], result["after"]
    assert len(before["somik.robot._fk_kernel"]) == 1
    assert len(before["somik._kernels.train_planar"]) == 1
    assert after == before


@pytest.fixture(scope="module")
def app() -> Iterator[App]:
    app = App(SomikConfig(), host="127.0.0.1", port=0)
    yield app
    app.stop()
