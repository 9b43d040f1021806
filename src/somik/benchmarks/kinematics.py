"""Kinematics speed: batched FK and Jacobian of the bundled arm against yourdfpy.

Forward kinematics of the default arm for 100 configurations, one batched call of
:meth:`somik.robot.Chain.fk` (every joint frame and the tool) against yourdfpy per configuration
(``update_cfg`` then ``get_transform`` of the tool frame).
"""

from __future__ import annotations

import numpy as np

from somik.benchmarks import fastest
from somik.data import bundled_urdf
from somik.robot import load_chain, load_urdf_model


def run(quick: bool = False) -> dict[str, float]:
    """Print and return the kinematics figures (times in seconds)."""
    repeats = 3 if quick else 20
    chain = load_chain()
    model = load_urdf_model(bundled_urdf())
    rng = np.random.default_rng(0)
    q = rng.uniform(chain.lower, chain.upper, (100, chain.n_joints))

    def per_configuration() -> None:
        for row in q:
            model.update_cfg(row)
            model.get_transform(chain.tool_frame)

    t_batched = fastest(lambda: chain.fk(q), repeats)
    t_yourdfpy = fastest(per_configuration, max(1, repeats // 4))
    t_jacobian = fastest(lambda: chain.jacobian(q), repeats)
    t_fk_one = fastest(lambda: [chain.fk(row) for row in q], repeats) / len(q)
    t_jacobian_one = fastest(lambda: [chain.jacobian(row) for row in q], repeats) / len(q)
    figures = {
        "fk_100_batched_s": t_batched,
        "fk_100_yourdfpy_s": t_yourdfpy,
        "fk_speedup": t_yourdfpy / t_batched,
        "jacobian_100_batched_s": t_jacobian,
        "fk_1_s": t_fk_one,
        "jacobian_1_s": t_jacobian_one,
    }
    print(f"FK, 100 configurations, batched somik.robot:  {t_batched * 1e3:9.3f} ms")
    print(f"FK, 100 configurations, yourdfpy one by one:  {t_yourdfpy * 1e3:9.3f} ms")
    print(f"speed-up (target >= 10x):                     {figures['fk_speedup']:9.1f} x")
    print(f"Jacobian (6 x 4), 100 configurations, batched: {t_jacobian * 1e3:8.3f} ms")
    print(f"FK, one configuration (q of shape (4,)):      {t_fk_one * 1e6:9.1f} us")
    print(f"Jacobian, one configuration:                  {t_jacobian_one * 1e6:9.1f} us")
    return figures
