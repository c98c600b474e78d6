# SPDX-License-Identifier: GPL-3.0-or-later
"""The stick-figure thumbnails of the Direct part's Alternatives: the figure's pixels lie on the
projected bones, the joints are drawn, a raised arm shows raised, left and right swap in a mirror."""
import numpy as np

from machinedancing.core.motion import pose_picture as pp
from machinedancing.core.motion import quat
from machinedancing.core.motion.skeleton import POSE_DIM, POSE_ROTATION_BONES, STANDARD, mirrored_pose, \
    pose_rotation_slice


def _rest(n: int = 1) -> np.ndarray:
    pose = np.zeros((n, POSE_DIM))
    for k in range(len(POSE_ROTATION_BONES)):
        pose[:, 3 + 4 * k + 3] = 1.0
    return pose


def _arm_up(pose: np.ndarray, bone: str = "左腕", angle: float = 2.0) -> np.ndarray:
    """The bone turned about MMD's −Z … +Z axis (its arm swung up over the shoulder)."""
    pose = pose.copy()
    sign = 1.0 if bone.startswith("左") else -1.0
    pose[:, pose_rotation_slice(POSE_ROTATION_BONES.index(bone))] = quat.from_axis_angle(
        np.array([0.0, 0.0, sign]), angle)
    return pose


def _distance_to_bones(points: np.ndarray) -> np.ndarray:
    """(S, S) pixel centres' distance to the nearest drawn bone or the head disc's edge (one pose)."""
    parents, children, _ = pp.figure_segments()
    r, c = np.mgrid[0:pp.SIZE, 0:pp.SIZE]
    px = np.stack([c + 0.5, r + 0.5], -1).reshape(-1, 2)
    best = np.full(px.shape[0], np.inf)
    for a, b in zip(points[parents], points[children]):
        t = np.clip(((px - a) @ (b - a)) / max((b - a) @ (b - a), 1e-12), 0, 1)
        best = np.minimum(best, np.linalg.norm(px - a - t[:, None] * (b - a), axis=1))
    radius = pp.HEAD_RADIUS * 0.92 * pp.SIZE / (pp.TOP - pp.FLOOR)
    best = np.minimum(best, np.maximum(np.linalg.norm(px - points[-1], axis=1) - radius, 0))
    return best.reshape(pp.SIZE, pp.SIZE)


def test_the_figure_lies_on_its_projected_bones_and_shows_every_joint():
    pose = _arm_up(_rest())
    image = pp.stick_figure(pose)
    assert image.shape == (pp.SIZE, pp.SIZE, 4) and image.dtype == np.float32
    points = pp.projected_joints(pose)[0]
    alpha = image[..., 3]
    far = _distance_to_bones(points) > 0.5 * pp.LINE_WIDTH + 1.0
    assert alpha[far].max() == 0.0                       # nothing drawn off the bones
    drawn = [j for j in range(STANDARD.num_bones) if "ＩＫ" not in STANDARD.names[j]]
    cols, rows = points[drawn, 0].astype(int), points[drawn, 1].astype(int)
    assert np.all(alpha[rows, cols] > 0.5)                # every joint drawn
    assert 0.02 < (alpha > 0.5).mean() < 0.2              # a figure, not a blot
    # the raised left wrist is above the head, on the picture's right (the model faces the viewer)
    wrist, head = points[STANDARD.index("左手首")], points[STANDARD.index("頭")]
    assert wrist[1] < head[1] and wrist[0] > pp.SIZE / 2
    rest = pp.projected_joints(_rest())[0]
    assert rest[STANDARD.index("左手首"), 1] > rest[STANDARD.index("頭"), 1]    # at rest: below the head


def test_a_mirrored_pose_is_the_picture_flipped_with_its_sides_recoloured():
    pose = _arm_up(_rest())
    image, mirror = pp.stick_figure(pose), pp.stick_figure(mirrored_pose(pose))
    flipped = mirror[:, ::-1]
    assert np.abs(flipped[..., 3] - image[..., 3]).mean() < 0.02
    blue = (image[..., 2] > image[..., 0] + 0.3) & (image[..., 3] > 0.5)     # the model's left limbs
    assert blue.sum() > 30
    assert np.mean(flipped[blue][:, 0] > flipped[blue][:, 2]) > 0.8        # orange once mirrored


def test_earlier_poses_are_faint_behind_the_last():
    poses = np.concatenate([_arm_up(_rest(), "右腕"), _arm_up(_rest())])
    image = pp.stick_figure(poses)
    points = pp.projected_joints(poses)
    ghost = points[0, STANDARD.index("右手首")].astype(int)
    solid = points[1, STANDARD.index("左手首")].astype(int)
    assert abs(image[ghost[1], ghost[0], 3] - pp.GHOST_ALPHA) < 0.1
    assert image[solid[1], solid[0], 3] > 0.9
    assert pp.stick_figure(poses[1:])[ghost[1], ghost[0], 3] == 0.0
