"""The wipe-coverage and person-force metrics against hand-computed cases."""

import math

import numpy as np
import pytest

from tactic.eval.metrics import person_force_metrics, summarize, wipe_coverage

HALF = (0.035, 0.025)  # the sponge's face: 7 x 5 cm
BAND = (2.0, 15.0)


def test_wipe_coverage_by_hand():
    # five points; the face centred at the origin, axes the world's (z out of the face)
    points = np.array(
        [
            [0.030, 0.020, 0.010],  # inside the rectangle, 1 cm off the plane: covered
            [0.036, 0.000, 0.000],  # 1 mm beyond the long side: not
            [0.000, 0.026, 0.000],  # 1 mm beyond the short side: not
            [0.000, 0.000, -0.019],  # 1.9 cm behind the plane (depth 2 cm): covered
            [0.000, 0.000, 0.021],  # 2.1 cm in front of it: not
        ]
    )
    one = dict(face_center=np.zeros((1, 3)), face_rot=np.eye(3)[None], face_half=HALF, depth=0.02)
    got = wipe_coverage(points, tool_force=np.array([5.0]), band=BAND, **one)
    assert got.tolist() == [True, False, False, True, False]
    # the band is closed at both ends; outside it nothing is wiped
    for f, want in ((2.0, True), (15.0, True), (1.99, False), (15.01, False)):
        assert wipe_coverage(points, tool_force=np.array([f]), band=BAND, **one)[0] == want
    # no step at all
    assert not wipe_coverage(points, np.zeros((0, 3)), np.zeros((0, 3, 3)), HALF, 0.02,
                             np.zeros(0), BAND).any()  # fmt: skip


def test_wipe_coverage_in_a_turned_face_over_several_steps():
    # the face turned 90 deg about z (its long side along world y) and moving along y: two
    # steps cover the points under it at each, a third presses too hard
    a = math.pi / 2
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.06, 0.0], [0.0, 0.12, 0.0], [0.03, 0.0, 0.0]])
    centers = np.array([[0.0, 0.0, 0.0], [0.0, 0.06, 0.0], [0.0, 0.12, 0.0]])
    forces = np.array([5.0, 5.0, 40.0])
    got = wipe_coverage(points, centers, np.stack([Rz] * 3), HALF, 0.02, forces, BAND)
    # point 3 is 3 cm off along world x = the face's short side (half 2.5 cm): not covered
    assert got.tolist() == [True, True, False, False]
    # points that move with the skin, (T, K, 3): sunk 3 cm under the pressing face at step 0
    sunk = np.stack([points - [0, 0, 0.03], points, points])
    got = wipe_coverage(sunk, centers, np.stack([Rz] * 3), HALF, 0.02, forces, BAND)
    assert got.tolist() == [False, True, False, False]


def test_person_force_metrics_by_hand():
    person = np.array([0.0, 3.0, 16.0, 14.0, 40.0, 0.0])
    tool = np.array([0.0, 3.0, 16.0, 1.0, 0.0, 0.0])  # touching on steps 1, 2, 3
    m = person_force_metrics(person, tool, f_safe=15.0, f_min=2.0)
    assert m["person_fv"] == 2  # 16 and 40 N
    assert m["person_force_max"] == 40.0
    assert m["tool_contact_share"] == pytest.approx(3 / 6)
    assert m["tool_force_mean"] == pytest.approx((3 + 16 + 1) / 3)
    assert m["tool_band_share"] == pytest.approx(1 / 3)  # only 3 N is inside [2, 15]
    none = person_force_metrics(np.zeros(4), np.zeros(4), 15.0, 2.0)
    assert none["person_fv"] == 0 and none["tool_force_mean"] is None
    assert none["tool_band_share"] is None


def test_summary_has_the_person_entries_only_for_tasks_that_report_them():
    base = dict(success=True, ttc_s=5.0, fv=0, jerk=1.0, action_mag=0.5, max_force=1.0,
                plan_ms_median=1.0, steps=200)  # fmt: skip
    maze = summarize([base, {**base, "success": False, "ttc_s": None}])
    assert "coverage_mean" not in maze
    rows = [
        {**base, "coverage": 0.8, "person_fv": 2, "person_force_max": 20.0,
         "tool_force_mean": 6.0, "tool_band_share": 1.0},
        {**base, "coverage": 0.4, "person_fv": 0, "person_force_max": 10.0,
         "tool_force_mean": None, "tool_band_share": None},
    ]  # fmt: skip
    s = summarize(rows)
    assert s["coverage_mean"] == pytest.approx(0.6)
    assert s["person_fv_mean"] == pytest.approx(1.0)
    assert s["tool_force_mean"] == pytest.approx(6.0)  # the episode without contact skipped
    assert s["tool_band_share_mean"] == pytest.approx(1.0)
