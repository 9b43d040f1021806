"""Bad values typed into every widget of a tab, sent over the websocket as a browser sends them:
each is refused with a notification, the widget gets its last valid value back, the session keeps
a valid configuration and loses nothing it computed (the learned trajectory, the tracking run),
and somik prints no traceback."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest

from somik.app import App, Session
from somik.app.probe import Probe, open_tab
from somik.config import config_from_dict, dumps_config, loads_config

CONFIG = config_from_dict({
    "learning": {"rows": 5, "cols": 5, "iterations": 300},
    "readout": {"samples": 30},
    "tracking": {"duration_s": 0.3, "settle_s": 0.1},
})

NAN, INF = math.nan, math.inf
BAD_NUMBERS = [NAN, INF, -INF, -1e308]
BAD_VECTORS = [[NAN, 0.0, 0.5], [INF, 0.0, 0.5], [0.0, -INF, 0.5], [1e308, 0.0, 0.0]]
INTEGER_WIDGETS = ["Rows", "Cols", "Iterations", "Seed", "Iterations per frame"]
NUMBER_WIDGETS = ["φ start (°)", "φ end (°)", *INTEGER_WIDGETS, "Time (s)", "Duration (s)",
                  "Control rate (Hz)", "Settle (s)", "Kp waist", "Kd wrist"]
VECTOR_WIDGETS = ["Start (m)", "End (m)", "Phase 1", "Phase 7"]


@pytest.fixture(scope="module")
def tab() -> Iterator[tuple[Probe, Session]]:
    app = App(CONFIG, host="127.0.0.1", port=0)
    probe, session = open_tab(app, ready="Learn")
    probe.set_value("Lesson pace", False)  # stream at Iterations per frame
    probe.set_value("Iterations per frame", 100)
    assert probe.wait_for(lambda: session.view.speed == 100)
    probe.click("Learn")
    assert probe.wait_for(lambda: session.status_text().startswith("learned"), 20)
    probe.click("Track")
    assert probe.wait_for(lambda: "tracked (" in session.status_text(), 20)
    yield probe, session
    probe.close()
    app.stop()


def value_of(probe: Probe, label: str) -> object:
    uuid = probe.uuid(label)
    with probe._lock:
        message = probe.widgets[uuid]
        return message["props"].get("value", message.get("value"))  # updated, else created


def same(a: object, b: object) -> bool:
    return bool(np.array_equal(np.atleast_1d(np.asarray(a, dtype=float)),
                               np.atleast_1d(np.asarray(b, dtype=float)), equal_nan=True))


CASES = (
    [pytest.param(label, bad, id=f"{label}={bad}") for label in NUMBER_WIDGETS
     for bad in BAD_NUMBERS]
    + [pytest.param(label, 2.5, id=f"{label}=2.5") for label in INTEGER_WIDGETS]
    + [pytest.param(label, bad, id=f"{label}={bad}") for label in VECTOR_WIDGETS
       for bad in BAD_VECTORS]
)


@pytest.mark.parametrize(("label", "bad"), CASES)
def test_a_bad_value_is_refused_restored_and_loses_nothing(
    tab: tuple[Probe, Session], label: str, bad: object, capfd: pytest.CaptureFixture[str]
) -> None:
    probe, session = tab
    trajectory, result, config = session.exp.trajectory, session.exp.result, session.exp.config
    # the last valid value: the server's (the probe's record misses what the probe typed itself)
    shown = session.client.gui._gui_input_handle_from_uuid[probe.uuid(label)].value
    notes = len(probe.notifications)

    def refusals() -> list[tuple[str, str]]:  # not another notification (Track's limit warning
        return [n for n in probe.notifications[notes:] if "not accepted" in n[0]]  # comes late)

    probe.set_value(label, bad)
    assert probe.wait_for(refusals, 2.0), f"no refusal: {probe.notifications[notes:]}"
    body = refusals()[-1][1]
    assert body and "\n" not in body
    assert probe.wait_for(lambda: same(value_of(probe, label), shown)), "not restored in the tab"
    time.sleep(0.05)
    assert session.exp.config == config
    assert loads_config(dumps_config(session.exp.config)) == session.exp.config
    assert session.exp.trajectory is trajectory and session.exp.result is result  # nothing lost
    err = capfd.readouterr().err
    assert "Traceback" not in err, err
