"""Skin force attribution: a known force pressed on a pad, cross-checked by a touch sensor."""

import mujoco
import numpy as np
import pytest

from tactic.envs.scene import SceneConfig, build_arm_spec, index_arm
from tactic.envs.skin import ForceFilter, Skin, SkinConfig

Q_TEST = np.array([0.3, 0.6, 2.8, -1.2, 0.4, -0.7, 1.2])


def _press_scene(robot, pad: int, radius: float = 0.008):
    """Scene without gravity, a small free sphere resting on ``pad`` and a touch sensor."""
    spec = build_arm_spec(robot, SceneConfig())
    spec.option.gravity = [0, 0, 0]
    for name in robot.joint_names:  # an immovable arm: the test is about sensing, not motion
        spec.joint(name).armature = 1e6
    lay = robot.layout
    w, h = lay.pad_size
    link = spec.body(lay.links[pad])
    # touch site: the pad's square, thick enough to hold contact points inside the penetration
    site = spec.site(f"taxel{pad}")
    touch = link.add_site(
        name="touch_site",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=site.pos,
        quat=site.quat,
        size=[w / 2, h / 2, 0.02],
    )
    spec.add_sensor(
        name="touch",
        type=mujoco.mjtSensor.mjSENS_TOUCH,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=touch.name,
    )
    ball = spec.worldbody.add_body(name="ball")
    ball.add_freejoint(name="ball_free")
    ball.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[radius, 0, 0],
        mass=0.2,
        solref=[0.004, 1.0],
        condim=3,
        friction=[1.0, 0.005, 0.0001],
    )
    model = spec.compile()
    data = mujoco.MjData(model)
    ix = index_arm(model, robot)
    data.qpos[ix.robot_qpos] = Q_TEST
    mujoco.mj_forward(model, data)
    # place the ball on the pad, just touching
    b = model.body(lay.links[pad]).id
    R, p = data.xmat[b].reshape(3, 3), data.xpos[b]
    centre = p + R @ lay.positions[pad].numpy()
    normal = R @ lay.normals[pad].numpy()
    adr = model.jnt_qposadr[model.joint("ball_free").id]
    data.qpos[adr : adr + 3] = centre + normal * (radius + 0.0005)
    data.qpos[adr + 3 : adr + 7] = [1, 0, 0, 0]
    return model, data, ix, normal


@pytest.mark.parametrize("pad", [2, 8, 13, 18])  # one pad per mount
def test_pressed_pad_reads_the_applied_force(robot, pad):
    force = 10.0
    model, data, ix, normal = _press_scene(robot, pad)
    skin = Skin(model, robot, ix.robot_bodies, SkinConfig())
    ball = model.body("ball").id
    for _ in range(500):  # 0.5 s: the ball settles on the pad
        data.xfrc_applied[ball, :3] = -force * normal
        mujoco.mj_step(model, data)
    reading = skin.read(model, data)
    touch = data.sensor("touch").data[0]
    assert reading[pad] == pytest.approx(force, rel=0.01)
    assert touch == pytest.approx(force, rel=0.01)
    assert reading[pad] == pytest.approx(touch, rel=0.01)
    others = np.delete(reading, pad)
    assert np.all(others == 0)
    assert skin.unsensed == pytest.approx(0.0, abs=1e-9)


def test_attribution_by_geometry(robot, scene):
    model, data, ix = scene
    data.qpos[ix.robot_qpos] = Q_TEST
    mujoco.mj_forward(model, data)
    skin = Skin(model, robot, ix.robot_bodies, SkinConfig())
    lay = robot.layout
    t1, t2 = lay.tangents()
    for k in range(lay.n):
        b = model.body(lay.links[k]).id
        R, p = data.xmat[b].reshape(3, 3), data.xpos[b]
        local = lay.positions[k].numpy()
        n = lay.normals[k].numpy()
        # centre, slightly inside the surface (where MuJoCo puts contact points)
        assert skin.attribute(b, p + R @ (local - 0.003 * n), data) == k
        # well off the pad along the tangent: another pad or none, never this one
        off = local + 0.05 * t2[k].numpy()
        assert skin.attribute(b, p + R @ off, data) != k
        # far outside the surface: no pad
        assert skin.attribute(b, p + R @ (local + 0.05 * n), data) == -1
    # a body without pads
    assert skin.attribute(model.body("Bracelet_Link").id, data.xpos[0], data) == -1


def test_force_filter_median_then_lowpass():
    f = ForceFilter(2, window=3, alpha=0.5)
    seq = [[0, 0]] * 3 + [[10, 0], [0, 0], [4, 4], [4, 4]]
    out = [f(np.array(x, float)) for x in seq]
    # a one-sample 10 N spike never passes the median
    assert np.allclose(out[3], 0) and np.allclose(out[4], 0)
    # medians (4, 0) then (4, 4), each low-passed with alpha = 0.5
    assert np.allclose(out[5], [2.0, 0.0])
    assert np.allclose(out[6], [3.0, 2.0])
    f.reset()
    assert np.allclose(f(np.array([7.0, 1.0])), [7.0, 1.0])
    with pytest.raises(ValueError):
        ForceFilter(2, window=0)


def test_sensor_realism_is_off_by_default_and_configurable(robot):
    model, data, ix, normal = _press_scene(robot, 8)
    ball = model.body("ball").id
    for _ in range(300):
        data.xfrc_applied[ball, :3] = -10.0 * normal
        mujoco.mj_step(model, data)
    clean = Skin(model, robot, ix.robot_bodies, SkinConfig())
    assert np.array_equal(clean.read(model, data), clean.read(model, data))  # deterministic
    noisy = Skin(model, robot, ix.robot_bodies, SkinConfig(noise_std=0.5, offset_std=1.0))
    rng = np.random.default_rng(0)
    noisy.reset(rng)
    a, b = noisy.read(model, data, rng), noisy.read(model, data, rng)
    assert not np.array_equal(a, b)
    assert a[8] == pytest.approx(10.0 + noisy._offset[8], abs=2.5)
    # the driver filter smooths: a long median + low-pass reading varies less than raw
    filt = Skin(
        model, robot, ix.robot_bodies, SkinConfig(noise_std=0.5, median_window=5, lowpass_alpha=0.2)
    )
    filt.reset(np.random.default_rng(1))
    raw = [noisy.read(model, data, rng)[8] for _ in range(60)]
    smooth = [filt.read(model, data, rng)[8] for _ in range(60)]
    assert np.std(smooth[20:]) < 0.5 * np.std(raw[20:])


def test_attribution_matches_the_pad_frame_rule(robot, scene):
    """Skin.attribute against the rule written out with dot products on t1, t2 and n."""
    model, data, ix = scene
    data.qpos[ix.robot_qpos] = Q_TEST
    mujoco.mj_forward(model, data)
    cfg = SkinConfig()
    skin = Skin(model, robot, ix.robot_bodies, cfg)
    lay = robot.layout
    t1, t2 = (t.numpy() for t in lay.tangents())
    nrm, centre = lay.normals.numpy(), lay.positions.numpy()
    half = np.array(lay.pad_size) / 2 + cfg.tangent_tol
    rng = np.random.default_rng(0)
    hits = 0
    for k in range(lay.n):
        b = model.body(lay.links[k]).id
        R, p = data.xmat[b].reshape(3, 3), data.xpos[b]
        pads = [j for j in range(lay.n) if lay.links[j] == lay.links[k]]
        for _ in range(20):
            a = rng.uniform(-0.04, 0.04, 2)
            local = centre[k] + a[0] * t1[k] + a[1] * t2[k] + rng.uniform(-0.03, 0.02) * nrm[k]
            best, dist = -1, np.inf
            for j in pads:
                v = local - centre[j]
                u1, u2, un = v @ t1[j], v @ t2[j], v @ nrm[j]
                inside = abs(u1) <= half[0] and abs(u2) <= half[1]
                if inside and -cfg.depth_in <= un <= cfg.depth_out and np.hypot(u1, u2) < dist:
                    best, dist = j, np.hypot(u1, u2)
            assert skin.attribute(b, p + R @ local, data) == best
            hits += best >= 0
    assert 0.2 * 20 * lay.n < hits < 0.9 * 20 * lay.n  # both outcomes are exercised
