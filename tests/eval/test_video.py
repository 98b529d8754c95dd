"""Episode videos: frame layout and size, the streamed mp4 and its still, both camera paths."""

import numpy as np
import pytest

from tactic.eval.video import STRIP_HEIGHT, EpisodeVideo, compose_frame


def test_compose_frame_layout():
    H, W = 120, 200
    view = np.full((H, W, 3), 10, np.uint8)
    cam = np.zeros((8, 8, 3), np.uint8)
    cam[..., 1] = 200  # a green camera image
    hist = {"max_force": np.array([0.0, 5.0, 20.0]), "unsensed": np.zeros(3),
            "goal_dist": np.array([0.4, 0.3, 0.2])}  # fmt: skip
    frame = compose_frame(view, cam, np.ones((8, 8)), hist, 0.025, 1.0, 2.0, 15.0, "x")
    assert frame.shape == (H + STRIP_HEIGHT, W + H // 2, 3) and frame.dtype == np.uint8
    side = H // 2
    # the controller's camera sits top right, scaled to side x side (away from its label)
    np.testing.assert_array_equal(frame[side - 5, W + 5], [0, 200, 0])
    # a full mask is magma's brightest colour (pale yellow), below the camera
    assert frame[2 * side - 5, W + 5].min() > 150
    # the strip is drawn: not a blank canvas
    assert frame[H:].std() > 5


@pytest.mark.parametrize("images", [False, True])
def test_episode_video_streams_every_step_and_writes_a_still(tmp_path, images):
    import cv2

    from tactic.envs import make
    from tactic.envs.view import ViewConfig
    from tactic.eval.runner import run_episode
    from tactic.planners.controller import make_controller

    env = make("maze", seed=1, images=images, image_size=32, max_steps=6)
    ctrl = make_controller("joint-p", task=env.task)
    out = tmp_path / "ep.mp4"
    video = EpisodeVideo(env, out, ViewConfig(width=160, height=90), title="joint-p")
    tr = run_episode(env, ctrl, 1, on_observation=video.add)
    assert video.close() == out
    env.close()
    cap = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    assert len(frames) == tr.steps + 1  # the reset's frame and one per step
    assert frames[0].shape == (90 + STRIP_HEIGHT, 160 + 46, 3)  # 45 rounded up to even
    still = cv2.imread(str(out.with_suffix(".png")))
    assert still.shape == frames[0].shape
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp left
