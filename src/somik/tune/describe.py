"""What a somik study is, in words: user attributes of the study, written once when it is created,
so that a study read without somik (``optuna-dashboard``, ``optuna.load_study``) says what a
trial is, what it was measured on and what its parameters mean."""

from __future__ import annotations

from pathlib import Path

from somik.config import SomikConfig

from .family import COUNTS, OPTION_FIELDS, PARAM_LABELS, RANGES, TuneConfig, reference_learning


def _phases(config: SomikConfig) -> str:
    """The reference schedule the study's trials are measured against: the configured one,
    its phase ends scaled to the configured run length."""
    return "; ".join(f"until {p.until:,}: N {p.radius:g}, alpha {p.alpha:g}"
                     for p in reference_learning(config.learning).schedule)


def study_words(config: SomikConfig, tune: TuneConfig) -> dict[str, str]:
    """The study's user attributes that describe it (key -> a sentence), for a person."""
    learning, path = config.learning, config.path
    seeds = tune.seed_list(learning)
    counts = "; ".join(
        f"{COUNTS[c].label} ({'higher' if COUNTS[c].higher_is_better else 'lower'} is better)"
        for c in tune.counts)
    arm = Path(config.robot.urdf).name if config.robot.urdf else "the paper's bundled arm"
    searched = ", ".join(f"{name} = {PARAM_LABELS[name]} in [{lo:g}, {hi:g}]"
                         for name, (lo, hi, _) in RANGES.items())
    if tune.options:
        searched += ", and the lattice choices " + ", ".join(OPTION_FIELDS)
    return {
        "somik trial": (
            f"one learning schedule of the SOM, learned seed by seed on up to {len(seeds)} "
            f"seed{'s' if len(seeds) > 1 else ''} ({', '.join(map(str, seeds))}); each lattice "
            "read out with every neuron a waypoint (and tracked under PD control for the "
            "tracking objective); its values are the means over the seeds it was learned on of "
            "the counts in 'somik objective', one per objective of the study; a trial pruned "
            "after a few seeds was worse than the reference schedule (the first trial) by more "
            "than the noise and better on none"),
        "somik objective": f"{tune.objective}: {counts}",
        "somik parameters": searched + " (1, 1, 0, 1, 1 is the reference schedule itself)",
        "somik reference schedule": _phases(config),
        "somik scenario": (
            f"arm {arm} (tool frame {config.robot.tool_frame}); path from {path.start} to "
            f"{path.end} m, phi {path.phi_start_deg:g} to {path.phi_end_deg:g} deg; lattice "
            f"{learning.rows} x {learning.cols}, {learning.iterations:,} iterations, "
            f"{learning.sampling} sampling"),
        "somik seeds": ", ".join(map(str, seeds)),
    }
