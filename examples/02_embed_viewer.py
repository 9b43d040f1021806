"""Embed the somik viewer in your own viser app

Your own viser server, with your own GUI and scene, and a somik session (the learning lattice,
the arm, the tracking panels) in every browser tab that connects. Here, a course page: a short
note and a "Demo: unsuitable schedule" button that switches the tab's session to the paper's
unsuitable parameters and starts learning, and a marker at the path's end in the scene.

    python examples/02_embed_viewer.py              # then open http://127.0.0.1:8080
    python examples/02_embed_viewer.py --port 0 --serve-seconds 0    # set up, then exit
"""

from __future__ import annotations

import threading
import time

import tyro
import viser

from somik.app import Session, SharedArm
from somik.config import SomikConfig


class CourseApp:
    """A viser server of your own that gives every tab a somik session.

    Args:
        config: The configuration each session starts from (the paper's scenario by default).
        port: TCP port (0 picks a free one).
    """

    def __init__(self, config: SomikConfig, port: int = 8080) -> None:
        self.arm = SharedArm.load(config)  # the arm is loaded once, shared by every tab
        self.sessions: dict[int, Session] = {}
        self._lock = threading.Lock()
        self.server = viser.ViserServer(
            host="127.0.0.1", port=port, label="Robotics lab 3", verbose=False
        )
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    def _connect(self, client: viser.ClientHandle) -> None:
        session = Session(client, self.arm)  # somik's scene and panels in this tab
        # your own content, next to somik's: a note, a button driving the session, a marker
        with client.gui.add_folder("Lab 3"):
            client.gui.add_markdown(
                "Watch the lattice unfold onto the path, then try the schedule the paper "
                "calls unsuitable: its waypoints bunch up in dense and sparse parts."
            )
            demo = client.gui.add_button("Demo: unsuitable schedule")

        @demo.on_click
        def _(_: viser.GuiEvent) -> None:
            with session.gui_lock:
                session.do(lambda exp: exp.apply_preset("unsuitable"))
                session.learn()

        end = self.arm.config.path.end
        client.scene.add_icosphere("/lab3/goal", radius=0.02, color=(255, 140, 0), position=end)
        with self._lock:
            self.sessions[client.client_id] = session

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
        if session is not None:
            session.close()

    @property
    def port(self) -> int:
        return self.server.get_port()

    def stop(self) -> None:
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for session in sessions:
            session.close()
        self.server.stop()


def main(port: int = 8080, serve_seconds: float | None = None) -> None:
    """Serve the course app.

    Args:
        port: TCP port (0 picks a free one).
        serve_seconds: Stop after this many seconds (0: set up and exit); default until Ctrl-C.
    """
    app = CourseApp(SomikConfig(), port=port)
    print(f"course app at http://127.0.0.1:{app.port}", flush=True)
    try:
        if serve_seconds is None:
            while True:
                time.sleep(3600)
        time.sleep(serve_seconds)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()


if __name__ == "__main__":
    tyro.cli(main)
