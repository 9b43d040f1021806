"""The session's background threads: paced frames that pause at once, coalesced jobs, GUI
events run one at a time in the order submitted."""

from __future__ import annotations

import threading
import time

from somik.app.probe import wait_until
from somik.app.worker import FrameLoop, LatestJob, SerialQueue


def test_frame_loop_pause_means_no_frame_after_it_returns() -> None:
    count = [0]

    def frame() -> bool:
        count[0] += 1
        return True

    loop = FrameLoop("test-frames", frame, fps=500.0)
    try:
        loop.resume()
        deadline = time.monotonic() + 5.0
        while count[0] < 5 and time.monotonic() < deadline:
            time.sleep(0.001)
        assert count[0] >= 5
        loop.pause()
        frozen = count[0]
        time.sleep(0.05)
        assert count[0] == frozen
        assert not loop.running
    finally:
        loop.close()
    assert not loop.alive


def test_frame_loop_stops_itself_when_frame_says_done() -> None:
    left = [3]

    def frame() -> bool:
        left[0] -= 1
        return left[0] > 0

    loop = FrameLoop("test-done", frame, fps=1000.0)
    try:
        loop.resume()
        deadline = time.monotonic() + 5.0
        while loop.running and time.monotonic() < deadline:
            time.sleep(0.001)
        assert left[0] == 0
        assert loop.frames == 3
    finally:
        loop.close()


def test_frame_loop_survives_an_exception_and_reports_it() -> None:
    errors: list[BaseException] = []

    def frame() -> bool:
        raise RuntimeError("boom")

    loop = FrameLoop("test-error", frame, fps=1000.0, on_error=errors.append)
    try:
        loop.resume()
        deadline = time.monotonic() + 5.0
        while not errors and time.monotonic() < deadline:
            time.sleep(0.001)
        assert isinstance(errors[0], RuntimeError)
        assert loop.alive and not loop.running
    finally:
        loop.close()


def test_latest_job_runs_the_last_submission_and_drops_the_rest() -> None:
    release = threading.Event()
    started = threading.Event()
    seen: list[int] = []

    def job(arg: int) -> None:
        if arg == 0:
            started.set()
            release.wait(5.0)
        seen.append(arg)

    worker = LatestJob("test-latest", job)
    try:
        worker.submit(0)
        assert started.wait(5.0)
        for i in range(1, 101):
            worker.submit(i)
        release.set()
        assert worker.wait_idle(5.0)
        assert seen == [0, 100]
    finally:
        worker.close()
    assert not worker.alive


def test_serial_queue_runs_every_call_in_order_one_at_a_time_from_many_threads() -> None:
    """Submissions from 8 threads (each in its own order) all run, each thread's in its order,
    never two at once; an exception is reported and the queue goes on; close drops the rest."""
    ran: list[tuple[int, int]] = []
    inside = [0, 0]  # now, most at once
    errors: list[BaseException] = []

    def call(thread: int, i: int) -> None:
        inside[0] += 1
        inside[1] = max(inside[1], inside[0])
        time.sleep(0.0001)
        ran.append((thread, i))
        inside[0] -= 1
        if (thread, i) == (0, 0):
            raise ValueError("boom")

    queue = SerialQueue("test-serial", errors.append)
    try:
        def submit_all(thread: int) -> None:
            for i in range(50):
                queue.submit(lambda thread=thread, i=i: call(thread, i))

        submitters = [threading.Thread(target=submit_all, args=(k,)) for k in range(8)]
        for t in submitters:
            t.start()
        for t in submitters:
            t.join()
        assert queue.wait_idle()
        assert sorted(ran) == [(k, i) for k in range(8) for i in range(50)]
        for k in range(8):
            assert [i for t, i in ran if t == k] == list(range(50))
        assert inside[1] == 1
        assert [str(e) for e in errors] == ["boom"] and queue.runs == 400
        started = threading.Event()
        queue.submit(lambda: (started.set(), time.sleep(0.05)))
        queue.submit(lambda: ran.append((-1, -1)))
        assert started.wait(5.0)
    finally:
        queue.close()
    assert not queue.alive and (-1, -1) not in ran
    queue.submit(lambda: ran.append((-2, -2)))  # ignored once closed
    assert (-2, -2) not in ran


def test_frame_loops_sharing_a_budget_run_one_frame_at_a_time() -> None:
    """With ``frames_at_once=1`` four loops never have two frames in progress together (a
    counter of frames in flight, raised inside each frame), and every loop still runs."""
    from somik.app.budget import FrameBudget

    budget = FrameBudget(frames_per_s=200.0, tab_rate_hz=50.0, frames_at_once=1)
    lock = threading.Lock()
    in_flight, most, counts = [0], [0], [0, 0, 0, 0]

    def frame_of(k: int):
        def frame() -> bool:
            with lock:
                in_flight[0] += 1
                most[0] = max(most[0], in_flight[0])
            time.sleep(0.002)  # long enough for another loop's frame to start meanwhile
            with lock:
                in_flight[0] -= 1
                counts[k] += 1
            return True

        return frame

    loops = [FrameLoop(f"test-slot-{k}", frame_of(k), 50.0, period_s=budget.period_s,
                       slot=budget.slot) for k in range(4)]  # fmt: skip
    try:
        for loop in loops:
            loop.resume()
        wait_until(lambda: min(counts) >= 5, 10.0)
    finally:
        for loop in loops:
            loop.close()
    assert min(counts) >= 5
    assert most[0] == 1
    assert budget.slot_timeouts == 0


def test_frame_loop_runs_no_frame_until_ready() -> None:
    """A frame is due only once ``ready()`` holds (the tab received the last one): until then
    no frame runs and the loop counts the periods held; Pause still stops it."""
    ready = threading.Event()
    count = [0]

    def frame() -> bool:
        count[0] += 1
        return True

    loop = FrameLoop("test-ready", frame, fps=200.0, ready=ready.is_set)
    try:
        loop.resume()
        assert wait_until(lambda: loop.held >= 5, 5.0)
        assert count[0] == 0 and loop.frames == 0
        ready.set()
        assert wait_until(lambda: count[0] >= 3, 5.0)
        loop.pause()
        frozen = count[0]
        time.sleep(0.05)
        assert count[0] == frozen
    finally:
        loop.close()
    assert not loop.alive
