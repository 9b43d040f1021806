"""The classroom's load generator (somik.benchmarks.load) on a real ``somik serve``: its tabs
receive lattice frames, it reports its own processor time and the server's over the same
seconds, and the bench's idle-core figure is derived from them as it says."""

from __future__ import annotations

import math

import pytest

from somik.benchmarks import classroom, load


@pytest.mark.slow
def test_the_generator_counts_frames_and_the_server_time_they_cost() -> None:
    with classroom.served(workers=1) as server:
        tabs = load.learning_tabs(server.url, 2, 3.0, server_pid=server.pid)
    assert len(tabs.rates) == 2 and min(tabs.rates) > 0
    assert tabs.frames == pytest.approx(sum(tabs.rates) * tabs.seconds)
    assert tabs.server_cpu_s > 0
    assert tabs.server_ms_per_frame == pytest.approx(1000 * tabs.server_cpu_s / tabs.frames)
    assert 0 <= tabs.cores < 1 and tabs.server_cores > 0
    # derived: the cores over the time per frame and the tabs, at most a tab's own rate
    derived = classroom.idle_cores_rate(tabs, 2, 1.0, 50.0)
    assert derived == pytest.approx(min(50.0, 1.0 / (tabs.server_ms_per_frame / 1000 * 2)))
    without = load.TabLoad(tabs.rates, tabs.cpu_s, tabs.seconds)  # no server process given
    assert math.isnan(without.server_ms_per_frame) and math.isnan(without.server_cores)
