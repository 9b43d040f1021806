"""Hostile tabs, round two (issue 14): unfinished uploads are bounded per tab and per server,
over real websockets (:class:`somik.app.probe.Probe` sends what a browser would, or worse)."""

from __future__ import annotations

import time

import pytest

from somik.app import App
from somik.app.probe import Probe, open_tab
from somik.app.server import UploadLimits
from somik.config import MAX_CONFIG_BYTES, SomikConfig

LIMITS = UploadLimits(per_upload=MAX_CONFIG_BYTES, per_tab=2 * MAX_CONFIG_BYTES,
                      per_server=3 * MAX_CONFIG_BYTES)


@pytest.fixture(scope="module")
def app_options() -> dict[str, UploadLimits]:
    return {"uploads": LIMITS}


def unfinished_uploads(probe: Probe, count: int, prefix: str, size: int = 990_000) -> None:
    """The issue's attack: ``count`` uploads declared as ``size`` bytes in 2 parts, of which
    only part 0 is sent."""
    from viser._messages import FileTransferPart, FileTransferStartUpload

    source = probe.uuid("Load config")
    for i in range(count):
        transfer = f"{prefix}-{i}"
        probe.send(FileTransferStartUpload(source, transfer, f"{transfer}.toml", "text/plain", 2,
                                           size))
        probe.send(FileTransferPart(source, transfer, 0, b"#" * (size // 2)))


def refusals(probe: Probe) -> list[str]:
    return [body for title, body in probe.notifications if title == "Upload refused"]


def test_unfinished_uploads_are_bounded_per_tab(app: App) -> None:
    probe, session = open_tab(app, ready="Load config", timeout=60)
    cid = session.client.client_id
    try:
        unfinished_uploads(probe, 200, "tab")
        assert probe.wait_for(lambda: len(refusals(probe)) >= 198, 30), len(refusals(probe))
        assert "this tab's unfinished uploads would hold" in refusals(probe)[0]
        states = session.client.gui._current_file_upload_states
        assert len(states) == 2 and app.uploads.held(cid) <= LIMITS.per_tab
        assert session.exp.config == SomikConfig()  # nothing half-uploaded was applied
        good = b"[learning]\nrows = 4\n"  # a small config still fits beside the two
        probe.upload("Load config", "good.toml", good)
        assert probe.wait_for(lambda: session.exp.config.learning.rows == 4, 10)
    finally:
        probe.close()
    assert probe.wait_for(lambda: app.uploads.held(cid) == 0, 10)  # gone with its tab


def test_unfinished_uploads_are_bounded_per_server(app: App) -> None:
    tabs = [open_tab(app, ready="Load config", timeout=60) for _ in range(2)]
    try:
        unfinished_uploads(tabs[0][0], 2, "a")
        assert tabs[0][0].wait_for(lambda: app.uploads.held() >= 2 * 990_000, 10)
        unfinished_uploads(tabs[1][0], 2, "b")
        probe = tabs[1][0]
        assert probe.wait_for(lambda: any("the server holds" in b for b in refusals(probe)), 10)
        assert app.uploads.held() <= LIMITS.per_server
    finally:
        for probe, _ in tabs:
            probe.close()


# --------------------------------------------------------------------------------------------
# values that pass the wire and break later: refused at the edge, with the CLI's rules


def notes(probe: Probe, text: str) -> int:
    return sum(text in f"{title} {body}" for title, body in probe.notifications)


def send_value(probe: Probe, label: str, value: object) -> None:
    from viser._messages import GuiUpdateMessage

    probe.send(GuiUpdateMessage(probe.uuid(label), {"value": value}))


def test_wrong_typed_widget_values_are_refused_and_the_tab_keeps_working(app: App) -> None:
    probe, session = open_tab(app, timeout=60)
    try:
        before = session.exp.config
        send_value(probe, "Rows", "abc")
        assert probe.wait_for(lambda: notes(probe, "Rows: not accepted") == 1)
        for bad in ("", [1, 2]):
            send_value(probe, "Phase 1", bad)
        assert probe.wait_for(lambda: notes(probe, "Phase 1: not accepted") == 2)
        assert session.exp.config == before
        send_value(probe, "Phase 1", [50.0, 20.0, 0.35])  # a valid edit still works
        assert probe.wait_for(lambda: session.exp.config.learning.schedule[0].until == 50)
    finally:
        probe.close()


@pytest.mark.parametrize("bad", [1, 0.5, "no", "", [True], None])
def test_a_checkbox_sent_a_number_or_text_keeps_its_value(app: App, bad: object) -> None:
    """viser converts a value to its widget's type (``bool(1)``, ``bool("no")`` are true) before
    any callback could see what was sent: the server refuses it first, and shows the tab the
    value kept."""
    probe, session = open_tab(app, timeout=60)
    try:
        assert session.view.loop is False
        since = time.perf_counter()
        send_value(probe, "Loop", bad)
        assert probe.wait_for(lambda: notes(probe, "Loop: not accepted") == 1)
        assert notes(probe, "needs true or false") == 1
        uuid = probe.uuid("Loop")
        assert probe.wait_for(lambda: probe.first_update(
            uuid, since, lambda u: u.get("value") is False) is not None), "not shown again"
        assert session.view.loop is False
        assert session.client.gui._gui_input_handle_from_uuid[uuid].value is False
        send_value(probe, "Loop", True)  # a true or false is still taken
        assert probe.wait_for(lambda: session.view.loop is True)
    finally:
        probe.close()


def test_a_handle_sent_two_numbers_does_not_wedge_the_tab(app: App) -> None:
    import msgspec

    probe, session = open_tab(app, timeout=60)
    try:
        owner = probe.node_owner.get("/path/end", "")
        bad = {"type": "TransformControlsUpdateMessage", "name": "/path/end",
               "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.1, 0.2], "owner": owner}
        probe._ws.send(msgspec.msgpack.encode(bad))
        assert probe.wait_for(lambda: notes(probe, "a handle position must be 3 finite") == 1)
        assert not any(title == "Error" for title, _ in probe.notifications)
        end = session.exp.config.path.end
        probe.drag("/path/end", (0.45, 0.0, 0.35))  # later edits still work
        probe.release("/path/end")
        assert probe.wait_for(lambda: session.exp.config.path.end != end)
        probe.set_value("Rows", 4)
        assert probe.wait_for(lambda: session.exp.config.learning.rows == 4)
        assert not any(title == "Error" for title, _ in probe.notifications)
    finally:
        probe.close()


def test_a_deeply_nested_upload_is_one_line(app: App) -> None:
    probe, session = open_tab(app, ready="Load config", timeout=60)
    try:
        deep = b"[robot]\nurdf = " + b"[" * 600 + b"1" + b"]" * 600 + b"\n"
        probe.upload("Load config", "deep.toml", deep)
        assert probe.wait_for(lambda: notes(probe, "600 levels deep") == 1)
        assert session.exp.config == SomikConfig()
    finally:
        probe.close()


# --------------------------------------------------------------------------------------------
# a quieter server log


def test_rejected_messages_log_one_rate_limited_line_each(
    app: App, capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    from somik.app.probe import Probe

    probe, _ = open_tab(app, timeout=60)
    try:
        for _ in range(50):
            send_value(probe, "Rows", "abc")
        assert probe.wait_for(lambda: notes(probe, "Rows: not accepted") >= 50, 30)
    finally:
        probe.close()
    for _ in range(10):  # frames that are not viser messages end their connection
        garbage = Probe(f"ws://127.0.0.1:{app.port}")
        garbage._ws.send(b"\x00\x01 not msgpack")
        assert garbage.wait_for(lambda g=garbage: g.closed, 10)
    records = [r for r in caplog.records
               if r.name in ("somik.server", "websockets.server", "asyncio")]
    assert records, "nothing was logged"
    assert all(r.exc_info is None and "\n" not in r.getMessage() for r in records)
    assert all(r.getMessage().startswith("somik: rejected") for r in records)
    assert len(records) < 30, [r.getMessage() for r in records]  # 60 rejections, rate-limited
    assert "Traceback" not in capfd.readouterr().err


# --------------------------------------------------------------------------------------------
# small ones: a taken port, the server's URDF path


def test_a_taken_port_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    from somik.cli import main

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(SystemExit) as info:
            main(["serve", "--port", str(port)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err == (f"somik: error: port {port} on 127.0.0.1 is in use (Address already in use); "
                   "give another --port, or --port 0 for any free one\n")


def test_tabs_see_the_urdf_by_name_not_its_path(tmp_path) -> None:
    import shutil

    from somik.config import config_from_dict, dumps_config, loads_config
    from somik.data import bundled_urdf

    folder = tmp_path / "lecturer-private-folder"
    folder.mkdir()
    urdf = folder / "arm.urdf"
    shutil.copy(bundled_urdf(), urdf)
    app = App(config_from_dict({"robot": {"urdf": str(urdf)}}), host="127.0.0.1", port=0)
    try:
        probe, session = open_tab(app, ready="Load config", timeout=60)
        shown = dumps_config(session.exp.shown_config())
        assert 'urdf = "arm.urdf"' in shown and "lecturer-private-folder" not in shown
        session.notify("URDF", f"mesh {folder}/meshes/a.stl of {urdf} cannot be read")
        assert probe.wait_for(lambda: notes(probe, "mesh a.stl of arm.urdf cannot be read") == 1)
        assert not any("lecturer-private" in t + b for t, b in probe.notifications)
        probe.upload("Load config", "back.toml", shown.encode())  # its own download, back
        assert probe.wait_for(lambda: "(loaded back.toml)" in session.status_text())
        assert not any("ignored" in b for _, b in probe.notifications)
        assert loads_config(shown).robot.urdf == "arm.urdf"
        probe.close()
    finally:
        app.stop()
