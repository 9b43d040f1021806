"""The Export tab: the trajectory and tracking CSVs, the TOML config, loading a config, and a
recording of the 3D scene as a self-contained HTML replay."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from somik.errors import SomikError
from somik.experiment import Changed

from ..view import Shown
from ..widgets import Binder
from .controls import Controls


class ExportTab:
    """The export widgets (``load_both``: loads an uploaded file of two runs, a comparison's,
and says whether it was one)."""

    def __init__(self, gui: Any, binder: Binder, ctl: Controls,
                 load_both: Callable[[str, bytes], bool] = lambda name, content: False) -> None:
        self.ctl = ctl
        button = binder.button
        self.download_trajectory = button(gui.add_button("Download trajectory CSV"),
                                          ctl.download_trajectory, "Download")
        self.download_tracking = button(gui.add_button("Download tracking CSV"),
                                        ctl.download_tracking, "Download")
        self.download_config = button(gui.add_button("Download config (TOML)"),
                                      ctl.download_config, "Download")
        self.upload = gui.add_upload_button("Load config", mime_type=".toml,text/plain")
        self.save_replay = button(gui.add_button(
            "Save replay (HTML)",
            hint="Download the learning run (every recorded frame, at Replay's 1x) and the "
            "tracking run on screen as one HTML page that replays them in any browser, "
            "without somik; no need to record first",
        ), ctl.save_replay, "Save replay")
        self.record = button(gui.add_button(
            "Record scene",
            hint="Record what the 3D view shows from now on, at the pace it happens (a pause "
            "longer than 1 s is kept as 1 s, so an idle minute adds 1 s); the button shows "
            "the seconds and frames recorded so far; press again to stop and download them "
            "all as one HTML page",
        ), ctl.toggle_record, "Record")

        def on_upload(file: Any) -> None:
            with binder.gui_lock:
                try:
                    if not load_both(file.name, file.content):  # a comparison's two runs
                        ctl.load_config(file.name, file.content)
                except SomikError as exc:
                    ctl.notify("Load config: not accepted", str(exc), error=True)

        binder.on_event(self.upload, self.upload.on_upload, on_upload)

    def show(self, changed: Changed, shown: Shown, streaming: bool) -> None:
        """Record's label: what a click does, and while recording, its length so far (the
        replay's time, s, and its frames), shown again with every frame."""
        recorder = self.ctl.recorder
        label = ("Record scene" if recorder is None else
                 f"Stop recording ({recorder.length_text()}) and download HTML")
        if self.record.label != label:
            self.record.label = label
