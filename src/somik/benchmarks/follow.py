"""A lecture: ``somik serve --lecture`` with one lecturer and a class of followers.

``somik serve --lecture`` runs as its own process (its default: a worker process per core,
the lecture carried between them by the listening process); the lecturer is a headless tab
(:class:`somik.app.probe.Probe`) that unticks Lesson pace, sets 10 iterations a frame (10x10
lattice) and presses Learn; the followers open the class's link. Most followers are headless
websocket clients that count the lattice frames they receive (:class:`Counter`: each frame
decompressed and its messages read, not drawn); up to ``browsers`` of them are real Chromium
tabs (when /usr/bin/chromium and Playwright are here), which draw every frame in software on
this machine's cores, as a class's laptops would on theirs; their frames are not counted
(viser's client opens its websocket in a Web Worker, whose frames Playwright does not report),
only their load. Measured, over the same seconds:

- the lecturer's frames/s and each follower's (slowest and median), the server's cores used;
- the same with one more follower that never reads (its socket's receive buffer 4 kB): the
  others' and the lecturer's rates should not fall.

The machine's load average is printed with the figures.
"""

from __future__ import annotations

import contextlib
import re
import socket
import statistics
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import viser
import zstandard
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from somik.app.probe import Probe, start_learning, wait_until
from somik.app.viser_bridge import messages
from somik.benchmarks.classroom import cpu_s, load_text, served

FRAMES = "/som/tips"
TARGET_FOLLOWER_FRAMES_PER_S = 20.0
TARGET_LECTURER_FRAMES_PER_S = 30.0
CHROMIUM = Path("/usr/bin/chromium")


def _camera() -> bytes:
    """The first message a page sends (viser counts a tab as connected from it)."""
    return msgspec.msgpack.encode(messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(2.0, -2.0, 1.5), fov=1.0, near=0.01, far=100.0,
        image_height=720, image_width=1280, look_at=(0.0, 0.0, 0.5),
        up_direction=(0.0, 0.0, 1.0)).as_serializable_dict())


def _tab(url: str, receive_buffer: int | None = None) -> ClientConnection:
    host, port = re.match(r"ws://([^:/]+):(\d+)", url).groups()
    sock = socket.create_connection((host, int(port)))
    if receive_buffer is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
    ws = connect(url, sock=sock, subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                 open_timeout=60.0)
    ws.send(_camera())
    return ws


class Counter:
    """A headless follower: the times the lattice frames it receives arrived."""

    def __init__(self, url: str) -> None:
        self.ws = _tab(url)
        self.times: list[float] = []
        self._zstd = zstandard.ZstdDecompressor()
        self._thread = threading.Thread(target=self._read, name="somik-follower", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        with contextlib.suppress(ConnectionClosed):
            for data in self.ws:
                inner = self._zstd.decompress(data[16:16 + int.from_bytes(data[8:16], "little")],
                                              max_output_size=int.from_bytes(data[:8], "little"))
                if any(m.get("name") == FRAMES for m in msgspec.msgpack.decode(inner)["messages"]):
                    self.times.append(time.perf_counter())

    def count(self, since: float) -> int:
        return sum(1 for t in self.times if t > since)

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5.0)


@contextlib.contextmanager
def _browser_tabs(url: str, n: int) -> Iterator[list[Any]]:
    """``n`` real Chromium tabs on ``url``, each once it follows (none if Chromium or
    Playwright is not here)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        n = 0
    if n == 0 or not CHROMIUM.exists():
        yield []
        return
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"])
        pages = []
        for _ in range(n):
            page = browser.new_page(viewport={"width": 800, "height": 560})
            page.goto(url, timeout=240_000)
            pages.append(page)
        for page in pages:
            page.get_by_label("Follow").wait_for(timeout=240_000)  # drawn, following
        try:
            yield pages
        finally:
            browser.close()


def _rates(lecturer: Probe, followers: list[Counter], pid: int,
           seconds: float) -> tuple[float, list[float], float]:
    """The lecturer's frames/s, each headless follower's, and the server's cores used, over
    ``seconds``."""
    t0, cpu0 = time.perf_counter(), cpu_s(pid)
    time.sleep(seconds)
    wall = time.perf_counter() - t0
    rates = [f.count(t0) / wall for f in followers]
    return lecturer.count(FRAMES, t0) / wall, rates, (cpu_s(pid) - cpu0) / wall


def lecture(seconds: float, followers: int = 40, browsers: int = 2) -> dict[str, float]:
    """Frames/s of the lecturer and of each of ``followers`` (``browsers`` of them real
    Chromium tabs where there is one), without and with one follower that never reads."""
    out: dict[str, float] = {}
    with served(options=("--lecture",)) as server:
        server.all_ready()
        text = "".join(server.lines)
        link = re.search(r"websocket=(ws://\S+)", text).group(1)
        page_url = re.search(r"class's link.*?: (http\S+)", text).group(1)
        lecturer = Probe(link, timeout=60.0)
        tabs: list[Any] = []
        try:
            warm_from = start_learning(lecturer, iterations_per_frame=10, timeout=300.0)
            lecturer.wait_for(lambda: lecturer.count(FRAMES, warm_from) > 5, 300.0)
            lecturer.click("Pause")
            with _browser_tabs(page_url, min(browsers, followers)) as pages:
                tabs = [Counter(server.url) for _ in range(followers - len(pages))]
                wait_until(lambda: any(f"{followers} follow" in str(m["props"].get("_markdown"))
                                       for m in list(lecturer.elements.values())), 120.0)
                lecturer.click("Reset")
                lecturer.click("Learn")
                time.sleep(1.5)  # every follower streaming
                how = f"{server.workers} worker processes" if server.workers > 1 else "one process"
                print(f"a lecture on somik serve --lecture ({how}; the lecturer learning 10x10 "
                      f"at 10 iterations a frame; {followers} followers, {len(pages)} of them "
                      f"Chromium tabs, drawn, not counted; {load_text()})")  # fmt: skip
                print("                      lecturer  headless followers (slowest, median)  "
                      "server cores used")  # fmt: skip
                stalled = None
                for label in ("all reading", "one more stalled"):
                    if label == "one more stalled":
                        stalled = _tab(server.url, receive_buffer=4096)  # never read
                        time.sleep(1.0)
                    rate, rates, cores = _rates(lecturer, tabs, server.pid, seconds)
                    key = "" if stalled is None else "_one_stalled"
                    out[f"lecture_lecturer_frames_per_s{key}"] = rate
                    out[f"lecture_follower_frames_per_s_min{key}"] = min(rates)
                    out[f"lecture_follower_frames_per_s_median{key}"] = statistics.median(rates)
                    out[f"lecture_server_cores{key}"] = cores
                    print(f"{label:20s}  {rate:8.1f}  {min(rates):10.1f} "
                          f"{statistics.median(rates):10.1f}                    {cores:6.2f}  "
                          f"({load_text()})", flush=True)  # fmt: skip
                if stalled is not None:
                    stalled.close()
                out["lecture_followers"] = float(followers)
                out["lecture_browser_tabs"] = float(len(pages))
        finally:
            for tab in tabs:
                tab.close()
            lecturer.close()
    print(f"(targets: >= {TARGET_FOLLOWER_FRAMES_PER_S:g} frames/s for each of 40 followers, "
          f">= {TARGET_LECTURER_FRAMES_PER_S:g} for the lecturer, with or without a stalled "
          "follower)")  # fmt: skip
    return out
