# SPDX-License-Identifier: GPL-3.0-or-later
"""Quaternion helpers, vectorised over leading axes.

Convention everywhere in ``core``: quaternions are stored **x, y, z, w** (the
order VMD files use), as float arrays of shape ``(..., 4)``.  Rotations act on
column vectors with the usual right-handed formulas; applied to MMD's raw
coordinates this reproduces MMD's own forward kinematics (see ``skeleton``).

q and -q are the same rotation: use :func:`align_to` / :func:`make_continuous`
before averaging, blending or measuring distances, and :func:`normalize` after
blending.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "identity", "normalize", "multiply", "conjugate", "rotate", "multiply_cm", "conjugate_cm", "rotate_cm", "normalize_cm",
    "from_axis_angle",
    "to_axis_angle", "to_matrix", "from_matrix", "rotation_between", "slerp",
    "nlerp", "align_to", "make_continuous", "angle_between", "angle",
]

_EPS = 1e-12


def identity(shape=()) -> np.ndarray:
    """Identity quaternions of the given leading shape: ``shape + (4,)``."""
    shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    q = np.zeros(shape + (4,))
    q[..., 3] = 1.0
    return q


def _cm(x) -> np.ndarray:
    """A float view ``(C, ...)`` of ``x (..., C)`` (``np.moveaxis(x, -1, 0)`` without its checks,
    which cost more than the arithmetic on a few quaternions)."""
    x = np.asarray(x, dtype=float)
    return x.transpose((x.ndim - 1,) + tuple(range(x.ndim - 1))) if x.ndim > 1 else x


def _last(x: np.ndarray) -> np.ndarray:
    """The inverse view of :func:`_cm`: ``(..., C)`` from ``(C, ...)``."""
    return x.transpose(tuple(range(1, x.ndim)) + (0,)) if x.ndim > 1 else x


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``; a zero quaternion becomes the identity (:func:`normalize_cm`'s arithmetic)."""
    return _last(normalize_cm(_cm(q)))


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (apply b first, then a). Shapes broadcast, ``(..., 4)``
    (:func:`multiply_cm`'s arithmetic)."""
    return _last(multiply_cm(_cm(a), _cm(b)))


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion), ``(..., 4)``."""
    out = np.array(q, dtype=float)
    np.negative(out[..., :3], out=out[..., :3])
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``; shapes broadcast
    (:func:`rotate_cm`'s arithmetic)."""
    return _last(rotate_cm(_cm(q), _cm(v)))


def _broadcast(a: tuple, b: tuple) -> tuple:
    """``np.broadcast_shapes(a, b)`` (which costs microseconds a call) with equal shapes looked at first."""
    return a if a == b else np.broadcast_shapes(a, b)


def multiply_cm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of component-major quaternions ``(4, ...)`` (each component
    contiguous: twice as fast as on ``(..., 4)`` views); the shapes after the first broadcast."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    shape = _broadcast(a.shape[1:], b.shape[1:])
    out = np.empty((4,) + shape)
    if out.size < 1024:                 # a few quaternions: fewer calls
        out[0] = aw * bx + ax * bw + ay * bz - az * by
        out[1] = aw * by - ax * bz + ay * bw + az * bx
        out[2] = aw * bz + ax * by - ay * bx + az * bw
        out[3] = aw * bw - ax * bx - ay * by - az * bz
        return out
    # many: the same sums, left to right, into the output with one temporary (the same
    # operations in the same order, so the same bits, and no fresh arrays)
    t = np.empty(shape)
    m = np.multiply
    o = out[0, ...]
    m(aw, bx, out=o)
    o += m(ax, bw, out=t)
    o += m(ay, bz, out=t)
    o -= m(az, by, out=t)
    o = out[1, ...]
    m(aw, by, out=o)
    o -= m(ax, bz, out=t)
    o += m(ay, bw, out=t)
    o += m(az, bx, out=t)
    o = out[2, ...]
    m(aw, bz, out=o)
    o += m(ax, by, out=t)
    o -= m(ay, bx, out=t)
    o += m(az, bw, out=t)
    o = out[3, ...]
    m(aw, bw, out=o)
    o -= m(ax, bx, out=t)
    o -= m(ay, by, out=t)
    o -= m(az, bz, out=t)
    return out


def normalize_cm(q: np.ndarray, *, in_place: bool = False) -> np.ndarray:
    """Unit component-major quaternions ``(4, ...)``; a zero quaternion becomes the identity.
    ``in_place``: divide ``q`` itself when none is zero (no new array)."""
    x, y, z, w = q
    n = np.sqrt(x * x + y * y + z * z + w * w)
    ok = n > _EPS
    if ok.all():
        return np.divide(q, n, out=q) if in_place else q / n
    out = np.where(ok, q / np.maximum(n, _EPS), 0.0)
    out[3] = np.where(ok, out[3], 1.0)
    return out


def conjugate_cm(q: np.ndarray) -> np.ndarray:
    """:func:`conjugate` of component-major quaternions ``(4, ...)``."""
    out = q.copy()
    np.negative(out[:3], out=out[:3])
    return out


def rotate_cm(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate component-major vectors ``v (3, ...)`` by unit quaternions ``q (4, ...)``."""
    x, y, z, w = q
    vx, vy, vz = v
    # t = 2 u × v, result v + w t + u × t, written out per component (np.cross is slow)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty((3,) + _broadcast(q.shape[1:], v.shape[1:]))
    out[0] = vx + w * tx + (y * tz - z * ty)
    out[1] = vy + w * ty + (z * tx - x * tz)
    out[2] = vz + w * tz + (x * ty - y * tx)
    return out


def from_axis_angle(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` rotating by ``angle_rad (...)`` about ``axis (..., 3)``.

    The axis need not be unit length; a zero axis gives the identity.
    """
    axis = np.asarray(axis, dtype=float)
    angle_rad = np.asarray(angle_rad, dtype=float)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    unit = np.where(n > _EPS, axis / np.maximum(n, _EPS), 0.0)
    half = 0.5 * angle_rad[..., None]
    return np.concatenate([unit * np.sin(half), np.cos(half) * np.ones_like(n)], axis=-1)


def to_axis_angle(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit axis ``(..., 3)`` and angle in ``[0, 2π]`` ``(...)`` of unit quaternions."""
    q = normalize(q)
    s = np.linalg.norm(q[..., :3], axis=-1)
    ang = 2.0 * np.arctan2(s, q[..., 3])
    axis = np.where(s[..., None] > _EPS, q[..., :3] / np.maximum(s, _EPS)[..., None],
                    np.array([1.0, 0.0, 0.0]))
    return axis, ang


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in ``[0, π]`` of unit quaternions ``(..., 4)`` (sign-independent)."""
    q = np.asarray(q, dtype=float)
    s = np.linalg.norm(q[..., :3], axis=-1)
    return 2.0 * np.arctan2(s, np.abs(q[..., 3]))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in ``[0, π]`` of the rotation taking ``a`` to ``b``; sign-independent."""
    return angle(multiply(conjugate(a), b))


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` (for column vectors) of unit quaternions."""
    q = normalize(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` with ``w >= 0`` from rotation matrices ``(..., 3, 3)``.

    Uses the numerically stable branch per element (largest diagonal term).
    """
    m = np.asarray(m, dtype=float)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    out = np.empty((m.shape[0], 4))
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=-1)
    k = np.argmax(diag, axis=-1)
    for case in range(4):
        sel = k == case
        if not np.any(sel):
            continue
        a = m[sel]
        if case == 3:
            s = np.sqrt(1.0 + tr[sel]) * 2.0
            out[sel] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / s, (a[:, 0, 2] - a[:, 2, 0]) / s,
                                 (a[:, 1, 0] - a[:, 0, 1]) / s, 0.25 * s], axis=-1)
        else:
            i, j, l = case, (case + 1) % 3, (case + 2) % 3
            s = np.sqrt(1.0 + a[:, i, i] - a[:, j, j] - a[:, l, l]) * 2.0
            v = np.empty((a.shape[0], 4))
            v[:, i] = 0.25 * s
            v[:, j] = (a[:, j, i] + a[:, i, j]) / s
            v[:, l] = (a[:, l, i] + a[:, i, l]) / s
            v[:, 3] = (a[:, l, j] - a[:, j, l]) / s
            out[sel] = v
    out = normalize(out)
    out *= np.where(out[:, 3:] < 0, -1.0, 1.0)
    return out.reshape(shape + (4,))


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc unit quaternions ``(..., 4)`` rotating direction ``u`` onto ``v`` (``(..., 3)``).

    Antiparallel inputs rotate by π about an axis perpendicular to ``u``; a zero
    vector gives the identity.
    """
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    nu = np.linalg.norm(u, axis=-1, keepdims=True)
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = (nu[..., 0] > _EPS) & (nv[..., 0] > _EPS)
    u = u / np.maximum(nu, _EPS)
    v = v / np.maximum(nv, _EPS)
    c = np.sum(u * v, axis=-1)
    axis = np.cross(u, v)
    q = np.concatenate([axis, (1.0 + c)[..., None]], axis=-1)
    anti = c < -1.0 + 1e-9
    if np.any(anti):
        ua = u[anti]
        other = np.where(np.abs(ua[:, :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        perp = np.cross(ua, other)
        q[anti] = np.concatenate([perp, np.zeros((perp.shape[0], 1))], axis=-1)
    q = normalize(q)
    q[~ok] = np.array([0.0, 0.0, 0.0, 1.0])
    return q


def align_to(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Flip the sign of each ``q (..., 4)`` lying in the hemisphere opposite ``ref`` (broadcast)."""
    q = np.asarray(q, dtype=float)
    d = np.sum(q * np.asarray(ref, dtype=float), axis=-1, keepdims=True)
    return np.where(d < 0.0, -q, q)


def make_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Choose signs so consecutive quaternions along ``axis`` have a non-negative dot product.

    ``q`` has shape ``(..., 4)``; ``axis`` indexes one of the leading axes (time).
    The first element along ``axis`` keeps its sign.
    """
    q = np.moveaxis(np.asarray(q, dtype=float), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    d = np.einsum("...i,...i->...", q[1:], q[:-1])      # (np.sum over the last axis is slow)
    flips = np.concatenate([np.zeros((1,) + d.shape[1:], dtype=np.int64),
                            np.cumsum(d < 0.0, axis=0)], axis=0)
    sign = np.where(flips % 2 == 1, -1.0, 1.0)[..., None]
    return np.moveaxis(q * sign, 0, axis)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation from ``a`` to ``b`` (``(..., 4)``) at parameter ``t (...)``.

    Takes the shorter arc (b's sign is aligned to a); falls back to normalised
    lerp where the two are nearly equal.
    """
    a = normalize(a)
    b = align_to(normalize(b), a)
    t = np.asarray(t, dtype=float)[..., None]
    c = np.clip(np.sum(a * b, axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(c)
    s = np.sin(theta)
    near = s < 1e-6
    safe_s = np.where(near, 1.0, s)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe_s)
    wb = np.where(near, t, np.sin(t * theta) / safe_s)
    return normalize(wa * a + wb * b)


def nlerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised linear interpolation from ``a`` to ``b`` at ``t (...)``, signs aligned to ``a``."""
    a = np.asarray(a, dtype=float)
    b = align_to(b, a)
    t = np.asarray(t, dtype=float)[..., None]
    return normalize((1.0 - t) * a + t * b)
