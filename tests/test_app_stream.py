"""What a tab receives of the lattice, decoded from the websocket like a browser does: a
large lattice's compact frame (float16 positions, its edges one wireframe mesh on the neurons)
is the lattice within its stated error; a small one is sent in full. Real server on port 0,
real websocket client (:class:`somik.app.probe.Probe`)."""

from __future__ import annotations

import numpy as np

from somik.app import App
from somik.app.probe import open_tab, wait_until
from somik.app.scene import compact_error_m, lattice_edges


def _received_after_step(probe, session) -> tuple[np.ndarray, dict, dict]:
    """Step the lattice once and return it with the tips and edge-mesh props the tab has once
    its tips match the stepped lattice (to within the compact error; 30 s at most)."""
    session.step()
    with session.lock:
        p_tip = session.exp.snapshot.p_tip.reshape(-1, 3).copy()
    bound = compact_error_m(p_tip)

    def arrived() -> bool:
        points = probe.props("/som/tips").get("points")
        return points is not None and points.size == p_tip.size and bool(
            np.abs(points.reshape(-1, 3).astype(float) - p_tip).max() <= bound)

    wait_until(arrived, 30.0)
    return p_tip, probe.props("/som/tips"), probe.props("/som/edge_mesh")


def test_a_large_lattice_is_sent_compact_and_decodes_to_the_lattice(app: App) -> None:
    probe, session = open_tab(app)
    try:
        # full frame 0.21 MB > 8 MB/s / 50 frames/s
        session.do(lambda e: e.set_learning(rows=60, cols=60))
        p_tip, tips, mesh = _received_after_step(probe, session)
        assert session.scene.compact
        points = tips["points"]
        assert points.dtype == np.float16 and points.size == 3600 * 3
        error = np.abs(points.reshape(-1, 3).astype(float) - p_tip).max()
        bound = compact_error_m(p_tip)
        assert error <= bound
        assert bound < 0.5e-3  # this arm reaches under 1 m: under half a millimetre
        assert error > 0  # really rounded: float16, not the float32 positions
        vertices = mesh["vertices"].reshape(-1, 3)
        np.testing.assert_array_equal(vertices, p_tip.astype(np.float32))
        faces = mesh["faces"].reshape(-1, 3)
        assert np.array_equal(faces[:, 1], faces[:, 2])  # (a, b, b): the segment a-b
        assert {tuple(e) for e in faces[:, :2].tolist()} == {
            tuple(e) for e in lattice_edges(60, 60).tolist()}
        assert probe.node_visible.get("/som/edge_mesh") and not probe.node_visible.get(
            "/som/edges")
        assert session.scene.lattice_bytes() == 3600 * (6 + 12)  # against 3600 * 12 + 7080 * 24
    finally:
        probe.close()


def test_a_small_lattice_is_sent_in_full(app: App) -> None:
    probe, session = open_tab(app)
    try:
        p_tip, tips, _ = _received_after_step(probe, session)  # the default 10x10
        assert not session.scene.compact
        assert tips["points"].dtype == np.float32
        np.testing.assert_array_equal(tips["points"].reshape(-1, 3), p_tip.astype(np.float32))
        edges = probe.props("/som/edges")["points"].reshape(-1, 2, 3)
        np.testing.assert_array_equal(edges, p_tip.astype(np.float32)[lattice_edges(10, 10)])
        assert not probe.node_visible.get("/som/edge_mesh", False)
    finally:
        probe.close()


def test_a_counting_probe_counts_the_frames_a_decoding_one_sees() -> None:
    """Probe.count_only's count (the load generator's tabs): the lattice node's messages in a
    frame counted without decoding, as many as a full decode finds; a name inside a longer one
    (/som/tip in /som/tips) is not counted."""
    import msgspec
    import zstandard

    from somik.app.probe import count_names, decode_frame

    messages = [{"type": "SceneNodeUpdateMessage", "name": "/som/tips", "updates": {}},
                {"type": "SceneNodeUpdateMessage", "name": "/som/tips_old", "updates": {}},
                {"type": "SceneNodeUpdateMessage", "name": "/som/tips", "updates": {"a": 1}},
                {"type": "GuiUpdateMessage", "uuid": "x", "updates": {"value": "tips"}}]
    inner = msgspec.msgpack.encode({"messages": messages})
    packed = zstandard.ZstdCompressor().compress(inner)
    frame = len(inner).to_bytes(8, "little") + len(packed).to_bytes(8, "little") + packed
    decoded = [m for m in decode_frame(frame) if m.get("name") == "/som/tips"]
    assert count_names(frame, (b"/som/tips", b"/som/tip")) == [len(decoded), 0] == [2, 0]
