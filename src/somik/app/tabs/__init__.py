"""The GUI of one session: a status line and Show/Legend folders over five tabs (Path,
Learning, Tracking, Export, Compare), one module each.

Each tab builds and binds its widgets where it makes them, calls the experiment's commands (and
the session's stream controls) through :class:`~somik.app.tabs.controls.Controls`, and shows
again what a change names (``show``). :class:`Tabs` makes them in the order they appear.
"""

from __future__ import annotations

from typing import Any

from somik.experiment import Changed

from ..view import Shown
from ..widgets import Binder
from .compare import CompareTab
from .controls import Controls
from .export import ExportTab
from .learning import LearningTab
from .path import PathTab
from .top import TopPanel
from .tracking import TrackingTab


class Tabs:
    """Every panel of one tab's GUI.

    Args:
        gui: The tab's ``client.gui``.
        binder: Binds the widgets to the session's event thread.
        ctl: The session the widgets drive.
    """

    def __init__(self, gui: Any, binder: Binder, ctl: Controls) -> None:
        gui.configure_theme(control_width="large", show_share_button=False)
        self.top = TopPanel(gui, binder, ctl)
        self.group = tabs = gui.add_tab_group()
        with tabs.add_tab("Path"):
            self.path = PathTab(gui, binder, ctl)
        with tabs.add_tab("Learning"):
            self.learning = LearningTab(gui, binder, ctl, self.top)
        with tabs.add_tab("Tracking"):
            self.tracking = TrackingTab(gui, binder, ctl)
        with tabs.add_tab("Export"):
            self.export = ExportTab(gui, binder, ctl,
                                    lambda name, content: self.compare.load_both(name, content))
        with tabs.add_tab("Compare"):
            self.compare = CompareTab(gui, binder, ctl, tuned=self.learning.tune.chosen)
        self.panels = (self.path, self.learning, self.tracking, self.export, self.compare)

    def show(self, changed: Changed, shown: Shown = Shown.NOTHING, streaming: bool = False,
             status: str | None = None) -> None:
        """Show again what ``changed`` and ``shown`` name; the status line last."""
        for panel in self.panels:
            panel.show(changed, shown, streaming)
        if status is not None:
            self.top.show_status(status)

    def close(self) -> None:
        self.learning.tune.close()
        self.compare.close()
