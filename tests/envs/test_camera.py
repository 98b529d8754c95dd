"""The observation camera skips geoms drawn over by identical later ones, pixel for pixel."""

import mujoco
import numpy as np
import pytest

from tactic.envs import make
from tactic.envs.camera import Camera, overdrawn_groups


@pytest.mark.parametrize("task", ["maze", "bed-bathing"])
def test_skipping_overdrawn_meshes_leaves_every_image_unchanged(task):
    env = make(task, seed=3, images=True)
    env.reset()
    m, d = env.model, env.data
    cam = env.camera
    assert cam.hidden_groups == [1]  # the Kinova's visual meshes under their collision copies
    full = Camera(m, env.ix.camera, cam.height, cam.width, env.ix.geom_class,
                  skip_overdrawn=False)  # fmt: skip
    assert full.hidden_groups == []
    rng = np.random.default_rng(0)
    q0 = d.qpos.copy()
    arm_pixels = 0
    arm_classes = np.unique(env.ix.geom_class[np.asarray(m.geom_group) == 1])  # the arm's links
    try:
        for _ in range(6):  # random arm poses across the image
            d.qpos[:] = q0
            d.qpos[env.ix.robot_qpos] += rng.normal(0.0, 0.4, len(env.ix.robot_qpos))
            mujoco.mj_forward(m, d)
            a, b = cam.render(d), full.render(d)
            for k in ("rgb", "depth", "segmentation"):
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)
            ref = cam.render_reference(d)  # the public three-pass path skips them too
            np.testing.assert_array_equal(ref["rgb"], b["rgb"])
            arm_pixels += int(np.isin(b["segmentation"], arm_classes).sum())
    finally:
        full.close()
    assert arm_pixels > 100  # the arm is in view, so the check compares its pixels


def _model(xml_body: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(
        f"<mujoco><worldbody><body>{xml_body}</body></worldbody></mujoco>"
    )


def test_overdrawn_groups_needs_an_identical_later_opaque_twin():
    opt = mujoco.MjvOption()
    box = '<geom type="box" size=".1 .1 .1" group="{g}" rgba="1 1 1 {a}" pos="{p} 0 0"/>'
    twin = _model(box.format(g=1, a=1, p=0) + box.format(g=0, a=1, p=0))
    assert overdrawn_groups(twin, opt) == [1]
    # the later copy is the one that stays: an earlier group-0 copy does not hide group 0
    order = _model(box.format(g=0, a=1, p=0) + box.format(g=1, a=1, p=0))
    assert overdrawn_groups(order, opt) == [0]
    moved = _model(box.format(g=1, a=1, p=0) + box.format(g=0, a=1, p=0.01))
    assert overdrawn_groups(moved, opt) == []
    clear = _model(box.format(g=1, a=1, p=0) + box.format(g=0, a=0.5, p=0))  # see-through
    assert overdrawn_groups(clear, opt) == []
    extra = _model(box.format(g=1, a=1, p=0) + box.format(g=0, a=1, p=0)
                   + box.format(g=1, a=1, p=0.5))  # fmt: skip
    assert overdrawn_groups(extra, opt) == []  # group 1 holds a geom with no twin
    opt.geomgroup[0] = 0  # the twin is not drawn: nothing covers group 1
    assert overdrawn_groups(twin, opt) == []


def test_the_view_skips_them_too_with_the_same_picture():
    from tactic.envs.view import ThirdPersonView, ViewConfig

    env = make("maze", seed=1, images=False)
    env.reset()
    view = ThirdPersonView(env, ViewConfig(width=160, height=120))
    try:
        assert view._opt.geomgroup[1] == 0
        fast = view.render()
        view._opt.geomgroup[1] = 1
        np.testing.assert_array_equal(fast, view.render())
    finally:
        view.close()
