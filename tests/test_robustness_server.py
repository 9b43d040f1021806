"""Hostile tabs, round two (issue 14): unfinished uploads are bounded per tab and per server,
over real websockets (:class:`somik.app.probe.Probe` sends what a browser would, or worse)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from somik.app import App
from somik.app.probe import Probe, open_tab
from somik.app.server import UploadLimits
from somik.config import MAX_CONFIG_BYTES, SomikConfig

LIMITS = UploadLimits(per_upload=MAX_CONFIG_BYTES, per_tab=2 * MAX_CONFIG_BYTES,
                      per_server=3 * MAX_CONFIG_BYTES)


@pytest.fixture(scope="module")
def app() -> Iterator[App]:
    app = App(SomikConfig(), host="127.0.0.1", port=0, uploads=LIMITS)
    yield app
    app.stop()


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
    probe, session = open_tab(app, ready="Load config")
    cid = session.client.client_id
    try:
        unfinished_uploads(probe, 200, "tab")
        assert probe.wait_for(lambda: len(refusals(probe)) >= 198, 30), len(refusals(probe))
        assert "this tab's unfinished uploads would hold" in refusals(probe)[0]
        states = session.client.gui._current_file_upload_states
        assert len(states) == 2 and app.uploads.held(cid) <= LIMITS.per_tab
        assert session.config == SomikConfig()  # nothing half-uploaded was applied
        good = b"[learning]\nrows = 4\n"  # a small config still fits beside the two
        probe.upload("Load config", "good.toml", good)
        assert probe.wait_for(lambda: session.config.learning.rows == 4, 10)
    finally:
        probe.close()
    assert probe.wait_for(lambda: app.uploads.held(cid) == 0, 10)  # gone with its tab


def test_unfinished_uploads_are_bounded_per_server(app: App) -> None:
    tabs = [open_tab(app, ready="Load config") for _ in range(2)]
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
