"""The third-person view: pad colours by force, pixels of a pressed pad, markers, sizes."""

import numpy as np
import pytest

from tactic.envs.view import (
    HIGH_RGBA,
    IDLE_RGBA,
    LOW_RGBA,
    OVER_RGBA,
    ThirdPersonView,
    ViewConfig,
    force_colors,
)


def test_force_colors_follow_the_stated_ramp():
    """Idle below f_min, a straight line from yellow to red up to F_safe, magenta above."""
    f_min, f_safe = 2.0, 15.0
    f = np.array([0.0, 1.99, 2.0, 8.5, 15.0, 15.01, 100.0])
    c = force_colors(f, f_min, f_safe)
    assert c.shape == (7, 4)
    # the reference, written out by hand from the definition
    mid = [(a + b) / 2 for a, b in zip(LOW_RGBA, HIGH_RGBA, strict=True)]
    ref = np.array([IDLE_RGBA, IDLE_RGBA, LOW_RGBA, mid, HIGH_RGBA, OVER_RGBA, OVER_RGBA])
    np.testing.assert_allclose(c, ref, atol=1e-12)
    with pytest.raises(ValueError, match="f_safe > f_min"):
        force_colors(f, 15.0, 15.0)


@pytest.fixture(scope="module")
def maze():
    from tactic.envs import make

    env = make("maze", seed=0, images=False)
    env.reset()
    yield env
    env.close()


def _pad_facing_the_camera(env, view: ThirdPersonView) -> int:
    """The pad whose outward normal points most toward the free camera (likely visible)."""
    c = view.cfg
    az, el = np.radians(c.azimuth), np.radians(c.elevation)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    cam = np.asarray(c.lookat) - c.distance * forward
    d = env.data
    sites = env.ix.taxel_sites
    normals = d.site_xmat[sites].reshape(-1, 3, 3)[:, :, 2]  # each pad's z axis: its normal
    to_cam = cam - d.site_xpos[sites]
    to_cam /= np.linalg.norm(to_cam, axis=1, keepdims=True)
    return int(np.argmax((normals * to_cam).sum(1)))


def test_a_pressed_pad_turns_its_pixels_to_the_force_colour(maze):
    view = ThirdPersonView(maze, ViewConfig(width=320, height=180))
    try:
        idle = view.render(np.zeros(maze.robot.n_taxels))
        k = _pad_facing_the_camera(maze, view)
        f = np.zeros(maze.robot.n_taxels)
        f[k] = 40.0  # above F_safe: magenta
        pressed = view.render(f)
        again = view.render(np.zeros(maze.robot.n_taxels))
    finally:
        view.close()
    assert idle.shape == pressed.shape == (180, 320, 3) and idle.dtype == np.uint8
    np.testing.assert_array_equal(idle, again)  # the pad colours are restored after a frame
    changed = np.abs(pressed.astype(int) - idle.astype(int)).sum(-1) > 30
    assert changed.sum() >= 4, "the pressed pad should be visible"
    px = pressed[changed].astype(float) / 255
    # magenta: red and blue well above green (lighting scales all three)
    assert (px[:, 0] - px[:, 1]).mean() > 0.25 and (px[:, 2] - px[:, 1]).mean() > 0.25
    # only one pad changed: the changed pixels sit in one small region
    ys, xs = np.nonzero(changed)
    assert np.ptp(ys) < 40 and np.ptp(xs) < 40


def test_contacts_on_uncovered_links_and_the_goal_are_drawn(maze):
    """Markers are extra scene geoms: an orange sphere per unsensed contact, the goal."""
    view = ThirdPersonView(maze, ViewConfig(width=64, height=48))
    try:
        view.render()
        scene = view._renderer.scene
        rgba = np.array([scene.geoms[i].rgba for i in range(scene.ngeom)])
        n_goal = int(np.isclose(rgba, [0.1, 0.85, 0.25, 0.35], atol=1e-6).all(1).sum())
        assert n_goal == 1  # the success sphere
        pos, force, pad = maze.skin.contacts(maze.model, maze.data)
        assert pos.shape == (len(force), 3) and pad.shape == force.shape
        n_unsensed = int(np.isclose(rgba, [1.0, 0.45, 0.0, 0.95], atol=1e-6).all(1).sum())
        assert n_unsensed == int((pad < 0).sum())
    finally:
        view.close()


def test_skin_contacts_agree_with_the_skin_reading(maze):
    """Contacts attributed to pads sum to the noise-free reading; the rest is unsensed."""
    from tactic import keys

    td = maze.reset()
    goal = td.get(keys.GOAL_Q)
    for _ in range(50):  # drive into the poles
        td.set(keys.ACTION, (2.0 * (goal - td.get(keys.Q))).clamp(-1.0, 1.0))
        td = maze.step(td)["next"]
    m, d = maze.model, maze.data
    reading = maze.skin.contact_forces(m, d)
    pos, force, pad = maze.skin.contacts(m, d)
    assert len(force) > 0, "the P law should have reached a pole in 50 steps"
    summed = np.bincount(pad[pad >= 0], weights=force[pad >= 0], minlength=maze.robot.n_taxels)
    np.testing.assert_allclose(summed, reading, rtol=1e-12, atol=1e-12)
    assert force[pad < 0].sum() == pytest.approx(maze.skin.unsensed, rel=1e-12, abs=1e-12)
