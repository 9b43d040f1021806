"""How a session streams to its browser tab: the server's options, not the experiment's."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StreamOptions:
    """How a session streams to its browser tab. These shape the picture, not the experiment, so
    they are the server's options rather than part of the TOML configuration."""

    frame_rate_hz: float = 50.0
    """Target rate of the learning and playback streams, frames/s."""
    arm_rate_hz: float = 15.0
    """Most arm poses a second while the lattice streams (the arm follows the best unit)."""
    readout_interval_s: float = 0.05
    """Least time between two updates of the progress bar and readouts while streaming, s."""
    scrub_readout_neurons: int = 2500
    """Largest lattice whose waypoint readouts (spacing, dead units, within 1 cm) are worked out
    again for a scrubbed or replayed iteration; a larger lattice's say they are the final
    lattice's."""
    scrub_readout_interval_s: float = 0.5
    """Least time between two such readouts while a replay runs, s."""
    plot_interval_s: float = 0.1
    """Least time between two updates of the live error plot while streaming, s."""
    plot_points: int = 400
    """Most points sent per tracking plot curve (the simulation's samples are thinned to this;
    the learning error plot shows the timeline's frames)."""
    max_stream_bytes_per_s: float = 8e6
    """Budget of the lattice stream per tab, bytes/s: a lattice whose full frame would exceed
    it at ``frame_rate_hz`` is sent compact (positions as float16, its edges as one wireframe
    mesh on the neurons), and drawn at fewer frames/s if even that exceeds it; a 10x10 lattice
    (6 kB a frame) is never held back."""
    max_recording_s: float = 120.0
    """Longest scene recording kept for the HTML replay, s."""
    server_frames_per_s: float = 600.0
    """Frames/s the server streams for all its tabs together, shared equally by the tabs
    streaming (each at most ``frame_rate_hz``)."""
    frames_at_once: int = 1
    """Most tabs' frames in progress at once on the server (the others wait their turn, at
    most 0.1 s), so that viser's event loop, which sends every tab's frames, gets its turns of
    the interpreter."""
    metrics_rate_hz: float = 10.0
    """Most lattice-metric measurements a second while streaming (only for frames drawn, and
    in at most a quarter of the time)."""
    max_recording_bytes: float = 50e6
    """Most lattice data a recording holds, bytes (with the duration, bounds its memory)."""
    timeline_frames: int = 400
    """Most snapshots a learning run's timeline keeps (log-spaced, see somik.timeline)."""
    timeline_bytes: float = 64e6
    """Most bytes of lattice snapshots a timeline keeps (a large lattice gets fewer frames)."""
    lesson_phase_s: float = 4.0
    """Screen time of each schedule phase at lesson pace, s."""
    presentation_fill: float = 0.7
    """Share of the view's height the arm and path fill in presentation mode."""
    presentation_panel_px: float = 600.0
    """Width of the GUI panel in presentation mode, px (its plots grow with it)."""
    slow_step_s: float = 0.6
    """Screen time of each learning iteration under Slow steps, s."""
    replay_frames_per_s: float = 25.0
    """Recorded frames shown per second by Replay at 1x."""
