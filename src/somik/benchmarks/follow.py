"""A lecture: ``somik serve --lecture`` with one lecturer and a class of followers.

``somik serve --lecture`` runs as its own process (its default: a worker process per core,
the lecture carried between them by the listening process); the lecturer is a headless tab
(:class:`somik.app.probe.Probe`) that unticks Lesson pace, sets 10 iterations a frame (10x10
lattice) and presses Learn; the followers open the class's link. Most followers are headless
websocket clients that count the lattice frames they receive (:class:`Counter`: each frame
decompressed and its messages read, not drawn); up to ``browsers`` of them are real Chromium
tabs (when /usr/bin/chromium and Playwright are here), which draw every frame in software on
this machine's cores, as a class's laptops would on theirs. A Chromium tab's frames are counted
in its page (:data:`PAGE_COUNTER`): viser's client reads its websocket in a Web Worker, whose
frames Playwright does not report, and posts each frame's messages to the page; the counter
notes each batch holding a lattice frame as the page takes it.

Measurement starts once the lecturer has received :data:`WARM_FRAMES` lattice frames since
Learn, in a quick run as in a full one (a quick run only measures for fewer seconds): the
start of a learning run is not what a lecture streams for most of its length (its timeline
snapshots, each measured, are densest in the first thousand iterations, and followers are
still catching up from the snapshot). Measured, over the same seconds:

- the lecturer's frames/s, each headless follower's and each Chromium tab's (slowest and
  median), the server's cores used and its processor time per lattice frame of the lecture
  (all its processes' CPU seconds over the lecturer's frames: what a busier machine's wall
  clock does not show);
- the same with one more follower that never reads (its socket's receive buffer 4 kB): the
  others' and the lecturer's rates should not fall.

The machine's load average is printed with the figures.
"""

from __future__ import annotations

import contextlib
import dataclasses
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
WARM_FRAMES = 200
"""Lattice frames the lecturer receives after Learn before the figures are measured (2000
iterations at 10 a frame)."""

PAGE_COUNTER = """(() => {
  const Native = window.Worker;
  window.somikFrames = [];
  window.somikDraws = [];
  const drawn = (t) => { window.somikDraws.push(t); requestAnimationFrame(drawn); };
  requestAnimationFrame(drawn);
  window.Worker = class extends Native {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (event) => {
        const data = event.data;
        if (data && data.type === "message_batch"
            && data.messages.some((m) => m && m.name === "$FRAMES")) {
          window.somikFrames.push(performance.now());
        }
      });
    }
  };
})();""".replace("$FRAMES", FRAMES)
"""Run in a Chromium tab before viser's client: notes the time (ms, the page's clock) each
batch of messages holding a lattice frame reaches the page from viser's websocket worker
(``somikFrames``), and each animation frame the page draws (``somikDraws``)."""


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

    def count(self, since: float, until: float) -> int:
        return sum(1 for t in self.times if since < t <= until)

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
            page.add_init_script(PAGE_COUNTER)
            page.goto(url, timeout=240_000)
            pages.append(page)
        for page in pages:
            page.get_by_label("Follow").wait_for(timeout=240_000)  # drawn, following
        try:
            yield pages
        finally:
            browser.close()


def _page_clocks(pages: list[Any], reads: int = 5) -> list[float]:
    """Each Chromium tab's clock (``performance.now()``, s) minus this process's
    ``perf_counter``: of ``reads`` reads, the one answered soonest (read while the tabs are
    idle: a tab drawing a lecture in software may take seconds to answer)."""
    offsets = []
    for page in pages:
        best = (float("inf"), 0.0)
        for _ in range(reads):
            before = time.perf_counter()
            now = float(page.evaluate("performance.now()")) / 1000.0
            after = time.perf_counter()
            best = min(best, (after - before, now - (before + after) / 2.0))
        offsets.append(best[1])
    return offsets


def _page_counts(pages: list[Any], offsets: list[float], t0: float, t1: float,
                 what: str = "somikFrames") -> list[int]:
    """The lattice frames (``what``: or animation frames, ``somikDraws``) each Chromium tab
    took between ``t0`` and ``t1`` (perf_counter)."""
    return [int(page.evaluate(
        f"([lo, hi]) => window.{what}.filter((t) => t > lo && t <= hi).length",
        [1000.0 * (t0 + offset), 1000.0 * (t1 + offset)]))
        for page, offset in zip(pages, offsets, strict=True)]


@dataclasses.dataclass
class Stretch:
    """One measured stretch of the lecture: its frames/s and the server's processor time."""

    t0: float
    t1: float
    """Its start and end (perf_counter)."""
    lecturer: float
    followers: list[float]
    """Each headless follower's."""
    cores: float
    """The server's processes' CPU seconds per second."""
    cpu_ms_per_frame: float
    """The server's CPU milliseconds per lattice frame of the lecture."""


def _stretch(lecturer: Probe, followers: list[Counter], pid: int, seconds: float) -> Stretch:
    """The frames/s of the lecturer and of each headless follower, and the server's processor
    time, over ``seconds`` (the Chromium tabs' frames are read afterwards)."""
    t0, cpu0 = time.perf_counter(), cpu_s(pid)
    time.sleep(seconds)
    t1, cpu = time.perf_counter(), cpu_s(pid) - cpu0
    wall = t1 - t0
    frames = lecturer.count(FRAMES, t0)
    time.sleep(0.2)  # a frame sent just before t1 reaches the followers
    return Stretch(t0, t1, frames / wall, [f.count(t0, t1) / wall for f in followers],
                   cpu / wall, 1e3 * cpu / max(frames, 1))


def _slowest_median(rates: list[float]) -> str:
    return "     -      -" if not rates else f"{min(rates):6.1f} {statistics.median(rates):6.1f}"


def lecture(seconds: float, followers: int = 40, browsers: int = 2) -> dict[str, float]:
    """Frames/s of the lecturer and of each of ``followers`` (``browsers`` of them real
    Chromium tabs where there is one), without and with one follower that never reads, each
    over ``seconds`` once the lecture is :data:`WARM_FRAMES` frames in."""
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
                offsets = _page_clocks(pages)  # the lecture paused: the tabs idle
                lecturer.click("Reset")
                learn = lecturer.click("Learn")
                wait_until(lambda: lecturer.count(FRAMES, learn) >= WARM_FRAMES, 300.0)
                load_before = load_text()
                stretches = {"all reading": _stretch(lecturer, tabs, server.pid, seconds)}
                stalled = _tab(server.url, receive_buffer=4096)  # never read
                time.sleep(1.0)
                stretches["one more stalled"] = _stretch(lecturer, tabs, server.pid, seconds)
                stalled.close()
                load_after = load_text()
                how = f"{server.workers} worker processes" if server.workers > 1 else "one process"
                print(f"a lecture on somik serve --lecture ({how}; the lecturer learning 10x10 "
                      f"at 10 iterations a frame, measured {seconds:g} s from its "
                      f"{WARM_FRAMES}th frame; {followers} followers: {len(tabs)} headless, "
                      f"{len(pages)} Chromium tabs drawing)")  # fmt: skip
                print("                      lecturer  headless (slowest, median)  Chromium tabs "
                      "(slowest, median; drawn/s)  server cores  server CPU ms/frame")  # fmt: skip
                for label, r in stretches.items():
                    key = "" if label == "all reading" else "_one_stalled"
                    wall = r.t1 - r.t0
                    browsers_rates = [n / wall for n in _page_counts(pages, offsets, r.t0, r.t1)]
                    drawn = [n / wall for n in _page_counts(pages, offsets, r.t0, r.t1,
                                                            "somikDraws")]
                    out[f"lecture_lecturer_frames_per_s{key}"] = r.lecturer
                    out[f"lecture_follower_frames_per_s_min{key}"] = min(r.followers)
                    out[f"lecture_follower_frames_per_s_median{key}"] = statistics.median(
                        r.followers)
                    if browsers_rates:
                        out[f"lecture_browser_frames_per_s_min{key}"] = min(browsers_rates)
                        out[f"lecture_browser_frames_per_s_median{key}"] = statistics.median(
                            browsers_rates)
                        out[f"lecture_browser_drawn_per_s_median{key}"] = statistics.median(
                            drawn)
                    out[f"lecture_server_cores{key}"] = r.cores
                    out[f"lecture_server_cpu_ms_per_frame{key}"] = r.cpu_ms_per_frame
                    print(f"{label:20s}  {r.lecturer:8.1f}  {_slowest_median(r.followers)}"
                          f"                 {_slowest_median(browsers_rates)}; "
                          f"{statistics.median(drawn) if drawn else 0.0:4.1f}"
                          f"         {r.cores:5.2f}  {r.cpu_ms_per_frame:8.1f}",
                          flush=True)  # fmt: skip
                print(f"({load_before} before, {load_after} after)")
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


def run(quick: bool = False) -> dict[str, float]:
    """The lecture's figures: 40 followers (2 of them Chromium tabs) either way; ``quick``
    measures 3 s instead of 5 s per stretch, from the same point of the lecture (a Chromium tab
    drawing in software on a busy machine takes its frames in bursts seconds apart: a shorter
    stretch would count a burst, or none)."""
    return lecture(3.0 if quick else 5.0)
