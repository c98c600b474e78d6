# SPDX-License-Identifier: GPL-3.0-or-later
"""The feet measures: planted share and skating, the lower toe's height, EDGE's PFC."""
import numpy as np
import pytest

from machinedancing.core.evaluation import foot_measures
from machinedancing.core.motion.foot_contact import SOLE_FLOOR_LEVELS


def _soles(T=150):
    soles = np.zeros((T, 4, 3))
    soles[..., 1] = SOLE_FLOOR_LEVELS
    soles[:, 2:, 0] = 1.6                                       # the right foot beside the left
    return soles


def test_standing_still_is_planted_without_skating():
    soles = _soles()
    skating, share = foot_measures.planted(soles, 30.0)
    assert share == 1.0 and skating == 0.0
    assert foot_measures.lower_toe_p5(soles) == 0.0
    assert foot_measures.pfc(soles, np.zeros((150, 3)), 30.0) == 0.0


def test_a_slide_is_skating_and_fast_feet_are_not_planted():
    soles = _soles()
    soles[:, :2, 2] += np.arange(150)[:, None] * 0.1             # the left foot slides at 3 u/s
    soles[:, 2:, 2] += np.arange(150)[:, None] * 0.5             # the right foot moves at 15 u/s
    skating, share = foot_measures.planted(soles, 30.0)
    assert share == pytest.approx(0.5, abs=0.01) and skating == pytest.approx(3.0, rel=1e-6)
    m = foot_measures.foot_measures(soles, np.zeros((150, 3)), 30.0)
    assert m.report_skating == pytest.approx(1.5, rel=1e-2)      # 3 u/s on the two left points of four


def test_lower_toe_p5_is_how_far_the_toes_dip():
    soles = _soles(100)
    soles[:, 1, 1] = np.linspace(-0.5, 0.5, 100)                 # the left toe through the floor and up
    assert foot_measures.lower_toe_p5(soles) == pytest.approx(np.percentile(np.minimum(np.linspace(-0.5, 0.5, 100), 0), 5))


def test_pfc_is_high_only_when_the_body_accelerates_with_both_feet_moving():
    T = 150
    t = np.arange(T) / 30.0
    root = np.zeros((T, 3))
    root[:, 0] = np.sin(2 * np.pi * t)                           # the body sways to and fro
    soles = _soles(T)
    soles[:, :2, 0] += root[:, :1]                               # the left foot slides with it
    standing = foot_measures.pfc(soles, root, 30.0)
    soles[:, 2:, 0] += root[:, :1]                               # now both feet slide
    gliding = foot_measures.pfc(soles, root, 30.0)
    assert standing == 0.0 and gliding > 0.3
    # the same motion sampled at 60 fps scores the same (EDGE's 30 fps)
    t60 = np.arange(2 * T - 1) / 60.0
    root60 = np.zeros((t60.size, 3))
    root60[:, 0] = np.sin(2 * np.pi * t60)
    soles60 = np.zeros((t60.size, 4, 3))
    soles60[..., 1] = SOLE_FLOOR_LEVELS
    soles60[:, 2:, 0] = 1.6
    soles60[..., 0] += root60[:, :1]
    assert foot_measures.pfc(soles60, root60, 60.0) == pytest.approx(gliding, rel=0.05)


def test_joint_foot_measures_reads_the_sole_points_by_name():
    from machinedancing.core.motion.skeleton import STANDARD

    joints = np.tile(STANDARD.rest_heads, (30, 1, 1))
    m = foot_measures.joint_foot_measures(joints, 30.0)
    assert m.planted_share == 1.0 and m.lower_toe_p5 == 0.0
    body = [n for n in STANDARD.names if "ＩＫ" not in n]
    m2 = foot_measures.joint_foot_measures(joints[:, [STANDARD.index(n) for n in body]], 30.0, body)
    assert m2 == m


def _edge_pfc_of_one_clip(joints_m, up=1):
    """EDGE's ``eval/eval_pfc.py`` for one clip, written out from its definition: joints (S, 4 + 1, 3)
    in metres at 30 fps, the root last, the feet (left ankle, left foot, right ankle, right foot)."""
    dt = 1.0 / 30.0
    root = joints_m[:, 4]
    acc = (root[2:] - 2.0 * root[1:-1] + root[:-2]) / dt ** 2
    acc[:, up] = np.maximum(acc[:, up], 0.0)
    acc = np.linalg.norm(acc, axis=-1)
    acc = acc / acc.max()
    flat = [c for c in range(3) if c != up]
    feet = joints_m[:, :4][:, :, flat]
    v = np.linalg.norm(feet[2:] - feet[1:-1], axis=-1)
    return float(np.mean(np.minimum(v[:, 0], v[:, 1]) * np.minimum(v[:, 2], v[:, 3]) * acc)) * 10000.0


def test_pfc_is_edges_on_each_5_second_clip_in_metres():
    """Ours against EDGE's formula: 5-second clips at 30 fps (the rest of the dance dropped), MMD units
    as metres (0.08 m each), the root's upward acceleration only, each foot's slower point."""
    rng = np.random.default_rng(7)
    T = 2 * 150 + 40
    soles = _soles(T) + rng.normal(scale=0.3, size=(T, 4, 3)).cumsum(axis=0)
    root = rng.normal(scale=0.2, size=(T, 3)).cumsum(axis=0)
    joints = np.concatenate([soles, root[:, None]], axis=1) * foot_measures.METRES_PER_UNIT
    expected = np.mean([_edge_pfc_of_one_clip(joints[s:s + 150]) for s in (0, 150)])
    assert foot_measures.pfc(soles, root, 30.0) == pytest.approx(expected, rel=1e-12)
