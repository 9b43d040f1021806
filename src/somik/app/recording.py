"""A recording of one session's 3D scene, for a replay that plays offline (one HTML page)."""

from __future__ import annotations

import time

import viser


class Recorder:
    """Records the messages of one session's scene for an offline replay.

    Uses viser's scene serializer on this client's connection (the per-client counterpart of
    ``ViserServer.get_scene_serializer``, which only sees the scene shared by every client; viser
    1.1 has no public per-client one: :func:`~somik.app.viser_bridge.connection`). The session
    re-creates its scene right after this starts, so the recording holds the whole scene;
    :meth:`tick` inserts the wall time elapsed since the last frame, so the replay runs at the
    speed it was recorded. :meth:`html` is viser's ``StateSerializer.as_html``: the built client
    (one HTML file, scripts inline) with the recording embedded as base64, playable offline.
    """

    def __init__(
        self, client: viser.ClientHandle, max_duration_s: float, max_bytes: float,
        step_s: float | None = None,
    ) -> None:
        from .viser_bridge import connection as connection_of
        from .viser_bridge import messages

        connection = connection_of(client)
        self._serializer = connection.get_message_serializer(
            filter=lambda message: message.include_in_scene_serialization
        )
        # The replay opens on the view the user had when recording started.
        camera = client.camera
        for message in (
            messages.SetCameraUpDirectionMessage(tuple(map(float, camera.up_direction))),
            messages.SetCameraLookAtMessage(tuple(map(float, camera.look_at))),
            messages.SetCameraPositionMessage(tuple(map(float, camera.position))),
        ):
            connection.queue_message(message)
        self._last = time.perf_counter()
        self.duration_s = 0.0
        """Replay time recorded so far, s."""
        self.frames = 0
        """Frames recorded so far (each an atomic update of the scene)."""
        self.nbytes = 0
        """Array data recorded so far (lattice frames), bytes."""
        self.max_duration_s = max_duration_s
        self.max_bytes = max_bytes
        self.step_s = step_s
        """Replay time of each frame, s (None: the wall time since the last one)."""

    def tick(self) -> None:
        """Advance the replay clock by the wall time since the previous tick."""
        now = time.perf_counter()
        dt = min(now - self._last, 1.0) if self.step_s is None else self.step_s
        self._last = now  # idle time is squeezed to at most 1 s
        self._serializer.insert_sleep(dt)
        self.duration_s += dt
        self.frames += 1

    def length_text(self) -> str:
        """The recording's length so far in words: "12 s, 340 frames"."""
        return f"{self.duration_s:.0f} s, {self.frames} frame{'s' * (self.frames != 1)}"

    @property
    def full(self) -> bool:
        """Whether the recording reached its maximum duration or size."""
        return self.duration_s >= self.max_duration_s or self.nbytes >= self.max_bytes

    def html(self) -> str:
        """Stop recording; the replay as one self-contained HTML page (viser's client with the
        recording embedded)."""
        return self._serializer.as_html()
