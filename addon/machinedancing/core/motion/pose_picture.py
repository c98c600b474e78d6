# SPDX-License-Identifier: GPL-3.0-or-later
"""A small picture of a few poses: stick figures of the standard skeleton seen from the front.

Used for the Direct part's Alternatives (a thumbnail of each vocabulary's move).  Pure numpy:

* :func:`projected_joints`: the joints of 79-d poses (``Skeleton.joints_from_pose``) in image pixels,
  a front view (the model faces the viewer: its left, MMD +X, on the picture's right; +Y up) on a
  fixed scale and height, so figures of different moves compare, centred sideways on the poses' mean
  センター;
* :func:`stick_figure`: an RGBA image (rows top to bottom) of those poses, the last one solid and
  the earlier ones faint behind it; each bone a line from its parent's head to its own (anti-aliased),
  the head a disc, the model's left limbs blue, its right orange, the trunk light grey, the background
  transparent.
"""
from __future__ import annotations

import numpy as np

from . import quat
from .skeleton import POSE_POSITION_BONE as POSITION_BONE, STANDARD, Skeleton

__all__ = ["SIZE", "figure_segments", "projected_joints", "stick_figure"]

#: The picture's side in pixels (the panel's thumbnails).
SIZE = 96
#: The world heights (MMD units, +Y up) the picture's bottom and top rows show.
FLOOR, TOP = -1.0, 21.5
#: The head disc: its centre this far up the head bone (MMD units, the head's frame), its radius.
HEAD_UP, HEAD_RADIUS = 1.3, 1.15
#: Line widths in pixels at SIZE (they scale with the size).
LINE_WIDTH = 2.2
#: Opacity of the earlier (faint) poses.
GHOST_ALPHA = 0.35

_TRUNK = (0.88, 0.88, 0.88)
_LEFT = (0.35, 0.68, 1.0)
_RIGHT = (1.0, 0.58, 0.3)


def figure_segments(skeleton: Skeleton = STANDARD) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(parent indices (B,), child indices (B,), colours (B, 3)) of the bones drawn: every bone with a
    parent except the IK bones (their targets sit at the feet)."""
    parents, children, colours = [], [], []
    for j, p in enumerate(skeleton.parents):
        name = skeleton.names[j]
        if p < 0 or "ＩＫ" in name:
            continue
        parents.append(int(p))
        children.append(j)
        colours.append(_LEFT if name.startswith("左") else _RIGHT if name.startswith("右") else _TRUNK)
    return np.array(parents), np.array(children), np.array(colours, dtype=float)


def _scale(size: int) -> float:
    return 0.92 * size / (TOP - FLOOR)


def projected_joints(poses: np.ndarray, size: int = SIZE, skeleton: Skeleton = STANDARD) -> np.ndarray:
    """(T, J + 1, 2) the joints of ``poses (T, 79)`` in pixels (column, row from the top; pixel (c, r)
    spans c .. c + 1), the head disc's centre appended as point J."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    rot, trans = skeleton.pose_to_local(poses)
    heads, world = skeleton.forward_kinematics(rot, trans)

    head = skeleton.index("頭")
    up = np.broadcast_to(np.array([0.0, HEAD_UP, 0.0]), (poses.shape[0], 3))
    centre = heads[:, head] + quat.rotate(world[:, head], up)
    points = np.concatenate([heads, centre[:, None]], axis=1)
    points[..., 0] -= np.mean(heads[:, skeleton.index(POSITION_BONE), 0])   # the figures centred
    s = _scale(size)
    top = 0.5 * (size - s * (TOP - FLOOR))
    return np.stack([0.5 * size + points[..., 0] * s, top + (TOP - points[..., 1]) * s], axis=-1)


def _segment_coverage(a: np.ndarray, b: np.ndarray, half: float, size: int):
    """The pixels near segment a → b (2,) (pixel (c, r) centred at c + 0.5, r + 0.5) and their
    anti-aliased coverage: (rows (n,), columns (n,), coverage (n,)); empty off the picture."""
    lo = np.maximum(np.floor(np.minimum(a, b) - half - 1.0).astype(int), 0)
    hi = np.minimum(np.ceil(np.maximum(a, b) + half + 1.0).astype(int), size)
    if np.any(hi <= lo):
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    r, c = np.mgrid[lo[1]:hi[1], lo[0]:hi[0]]
    r, c = r.ravel(), c.ravel()
    d = b - a
    ex, ey = c + 0.5 - a[0], r + 0.5 - a[1]
    t = np.clip((ex * d[0] + ey * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
    return r, c, np.clip(half + 0.5 - np.hypot(ex - t * d[0], ey - t * d[1]), 0.0, 1.0)


def _over(dst: np.ndarray, colour: np.ndarray, alpha: np.ndarray) -> None:
    """Composite ``colour`` (P, 3) at ``alpha`` (P,) over ``dst`` (P, 4) (straight alpha), in place."""
    out_a = alpha + dst[:, 3] * (1.0 - alpha)
    w = np.divide(alpha, out_a, out=np.zeros_like(alpha), where=out_a > 0)
    dst[:, :3] = dst[:, :3] * (1.0 - w[:, None]) + colour * w[:, None]
    dst[:, 3] = out_a


def stick_figure(poses: np.ndarray, size: int = SIZE, skeleton: Skeleton = STANDARD) -> np.ndarray:
    """(size, size, 4) float32 RGBA in 0 .. 1, row 0 at the top: ``poses (T, 79)`` as stick figures,
    pose T − 1 solid, the others at ``GHOST_ALPHA`` behind it (module doc)."""
    points = projected_joints(poses, size, skeleton)
    parents, children, colours = figure_segments(skeleton)
    image = np.zeros((size * size, 4))
    half = 0.5 * LINE_WIDTH * size / SIZE
    radius = HEAD_RADIUS * _scale(size)
    palette = np.vstack([colours, _TRUNK])                  # (B + 1, 3): the bones, then the head
    for k, pts in enumerate(points):
        opacity = 1.0 if k == len(points) - 1 else GHOST_ALPHA
        best, top = np.zeros(size * size), np.zeros(size * size, dtype=int)
        shapes = [(pts[p], pts[q], half) for p, q in zip(parents, children)] + [(pts[-1], pts[-1], radius)]
        for n, (a, b, width) in enumerate(shapes):           # later bones (and the head) on top
            r, c, cover = _segment_coverage(a, b, width, size)
            at = r * size + c
            wins = cover >= np.maximum(best[at], 1e-9)
            best[at[wins]], top[at[wins]] = cover[wins], n
        _over(image, palette[top], opacity * best)
    return image.reshape(size, size, 4).astype(np.float32)
