# SPDX-License-Identifier: GPL-3.0-or-later
import json

import numpy as np

from machinedancing.core.motion import quat
from machinedancing.core.motion.skeleton import POSE_DIM, POSE_ROTATION_BONES, STANDARD


def test_rest_pose_fk_reproduces_rest_heads():
    T, J = 3, STANDARD.num_bones
    pos, rot = STANDARD.forward_kinematics(quat.identity((T, J)), np.zeros((T, J, 3)))
    np.testing.assert_allclose(pos, np.broadcast_to(STANDARD.rest_heads, pos.shape), atol=1e-12)
    np.testing.assert_allclose(rot, quat.identity((T, J)))


def test_rest_pose_vector_gives_rest_joints():
    pose = np.zeros((2, POSE_DIM))
    for k in range(len(POSE_ROTATION_BONES)):
        pose[:, 3 + 4 * k + 3] = 1.0
    np.testing.assert_allclose(STANDARD.joints_from_pose(pose)[0], STANDARD.rest_heads, atol=1e-12)


def test_rotating_upper_arm_moves_elbow_about_its_head():
    J = STANDARD.num_bones
    rot = quat.identity((1, J))
    arm, elbow, wrist = (STANDARD.index(n) for n in ("左腕", "左ひじ", "左手首"))
    rot[0, arm] = quat.from_axis_angle(np.array([0, 0, 1.0]), np.pi / 2)
    pos, _ = STANDARD.forward_kinematics(rot)
    heads = STANDARD.rest_heads
    np.testing.assert_allclose(pos[0, arm], heads[arm])
    for j in (elbow, wrist):
        d = heads[j] - heads[arm]
        np.testing.assert_allclose(pos[0, j] - heads[arm], [-d[1], d[0], d[2]], atol=1e-12)
    assert STANDARD.index("arm.L") == arm


def test_matches_reference_json(shared_data):
    ref = json.loads((shared_data / "skeleton" / "mmd_standard.json").read_text(encoding="utf-8"))
    assert [b["name"] for b in ref["bones"]] == list(STANDARD.names)
    for b in ref["bones"]:
        j = STANDARD.index(b["name"])
        np.testing.assert_allclose(STANDARD.rest_heads[j], b["head"])
        assert STANDARD.names_en[j] == b["name_en"]
        parent = STANDARD.parents[j]
        assert (None if parent < 0 else STANDARD.names[parent]) == b["parent"]
    assert list(POSE_ROTATION_BONES) == ref["paper_pose_vector"]["rotations"]
    for chain, spec in zip(STANDARD.ik_chains, ref["ik"]):
        assert (chain.ik_bone, chain.target, list(chain.chain), chain.iterations) == (
            spec["ik_bone"], spec["target"], spec["chain"], spec["iterations"])
        assert chain.max_angle_per_step_rad == spec["max_angle_per_step_rad"]
