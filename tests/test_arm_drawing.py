"""The arm drawn from somik's own joint transforms: each joint frame's pose in its parent equals
what yourdfpy (which viser's URDF helper reads) computes, on the bundled arm and on the panda
(fixed joints, finger joints off the chain, a mimic joint)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import viser.transforms as tf

from somik.app.arm_drawing import ArmDrawing
from somik.arms import published_urdf
from somik.data import bundled_urdf
from somik.robot import MeshWarning, load_chain, load_urdf_model


def yourdfpy_pose(model, joint) -> np.ndarray:
    return model.get_transform(joint.child, joint.parent)


@pytest.mark.parametrize("arm", ["bundled", "panda"])
def test_local_poses_equal_yourdfpy(arm: str) -> None:
    if arm == "bundled":
        urdf, tool = bundled_urdf(), "tool_tip"
    else:
        urdf, tool = published_urdf(arm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        model = load_urdf_model(urdf, build_scene_graph=True, load_meshes=True)
    chain = load_chain(urdf, tool)
    drawing = ArmDrawing.from_model(model)
    assert len(drawing.glb) == len(model.scene.geometry) > 0
    rng = np.random.default_rng(3)
    names = list(model.actuated_joint_names)
    for _ in range(5):
        cfg = rng.uniform(-1.0, 1.0, len(names))
        model.update_cfg(cfg)
        values = np.zeros(len(drawing.joint_names))
        for k, joint in enumerate(model.joint_map.values()):
            if joint.mimic is not None:
                driver = model.joint_map[joint.mimic.joint]
                base = cfg[names.index(driver.name)]
                values[k] = joint.mimic.multiplier * base + joint.mimic.offset
            elif joint.name in names:
                values[k] = cfg[names.index(joint.name)]
        wxyz, position = drawing.local_poses(values)
        for k, joint in enumerate(model.joint_map.values()):
            expected = yourdfpy_pose(model, joint)
            np.testing.assert_allclose(tf.SO3(wxyz[k]).as_matrix(), expected[:3, :3], atol=1e-12)
            np.testing.assert_allclose(position[k], expected[:3, 3], atol=1e-12)
    assert set(chain.joint_names) <= set(drawing.joint_names)


@pytest.mark.parametrize("arm", ["bundled", "so100"])
def test_world_points_are_where_yourdfpy_puts_the_meshes(arm: str) -> None:
    """The meshes' points at a pose (what presentation mode frames) lie in the bounds of
    yourdfpy's scene posed the same way, and reach most of them."""
    urdf, _ = (bundled_urdf(), "tool_tip") if arm == "bundled" else published_urdf(arm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        model = load_urdf_model(urdf, build_scene_graph=True, load_meshes=True)
    drawing = ArmDrawing.from_model(model)
    names = list(model.actuated_joint_names)
    cfg = np.random.default_rng(5).uniform(-1.0, 1.0, len(names))
    model.update_cfg(cfg)
    values = np.zeros(len(drawing.joint_names))
    for name, v in zip(names, cfg, strict=True):
        values[drawing.joint_names.index(name)] = v
    for k, joint in enumerate(drawing.joint_names):  # mimic joints follow their driver
        driver = drawing.driver[k]
        if driver is not None and driver != joint:
            values[k] = drawing.multiplier[k] * values[drawing.joint_names.index(driver)] + (
                drawing.offset[k])
    points = drawing.world_points(values)
    lo, hi = model.scene.bounds
    margin = 1e-6 + 1e-6 * np.ptp(model.scene.bounds)
    assert np.all(points >= lo - margin) and np.all(points <= hi + margin)
    assert np.all(np.ptp(points, axis=0) >= 0.9 * (hi - lo))
