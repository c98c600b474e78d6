# SPDX-License-Identifier: GPL-3.0-or-later
"""MMD-style CCD inverse kinematics, vectorised over frames.

One call solves one serial chain for many frames at once (numpy over the
frame axis; Python loops only over iterations and links).  The chain is given
root first: link 0 (e.g. 足) hangs from a parent whose world rotation is known
per frame, link ``l + 1`` hangs from link ``l``, and the effector (e.g. 足首) is
the head of the bone after the last link.  MMD lists the links the other way
round (ひざ, 足: nearest the effector first) and so does :class:`skeleton.IKChain`;
:func:`solve_ccd` takes them root first and visits them effector-first, as MMD.

What "MMD-style" means here (checked against the reference players: MMDAgent's
PMDIK, saba's MMDIkSolver, nanoem's Bone::solveConstraint, three.js' CCDIKSolver):

* Every frame starts from its keyed (FK) local rotations and runs up to
  ``iterations`` sweeps; a sweep visits each link once, effector-first.
* A free link turns by the shortest arc taking the effector direction onto the
  goal direction, both seen from the link's head in its own frame; the turn is
  applied in the link's local frame (``q ← q ⊗ step``).  Its angle is capped at
  ``unit_angle × (k + 1)`` for the k-th link counted from the effector (nanoem's
  reading of MMD; saba and MMDAgent cap every link at ``unit_angle``).  For the
  standard legs (unit 2 rad) this caps the knee step at 2 rad and leaves the
  thigh effectively free (4 rad > π); for the toes (unit 4 rad) nothing is capped.
* A hinge link (the knee) turns about its local X axis only.  Its angle θ is
  kept explicitly and clamped to ``hinge_limits`` after every step.  In raw MMD
  coordinates the knee bends forward for θ in [-π, -0.5°] (the standard model's
  PMX limits; right-handed players such as saba show them mirrored as
  [0.5°, 180°]): a negative turn about +X swings the shin's -Y direction towards
  +Z, behind the knee, since the model faces -Z.  A keyed knee starts from its
  twist about X (clamped into the limits); any other component of its key is
  dropped, as the Euler clamping of the players does.
* Hinge step.  ``hinge_step="reach"`` (the default) sets the knee, within its
  limits and capped per step as above, to the angle at which the distance from
  the thigh's head to the effector equals the distance to the goal (closed form,
  law of cosines); the following thigh step then aims the leg.  Reachable goals
  are met in one sweep (two when the cap binds) and the thigh turns by the
  shortest arc from its keyed rotation, which fixes the knee's swivel.
  ``hinge_step="aim"`` is the reference players' knee step: on the first sweep
  bend towards the allowed side by the full angle between the effector and
  goal directions (MMDAgent's "force rotating toward the limited direction",
  nanoem's first-iteration unit-X axis), later the signed angle about X between
  the two directions projected on the knee's YZ plane, then the clamp.  Near
  the straight leg that step is nearly singular: a crouch keyed only by
  lowering センター (goal straight below the knee) moves the knee by a tiny
  angle per sweep, and after MMD's 40 sweeps the ankle of the shared dances is
  still up to 0.41 MMD units from the goal (median 5e-4 to 1.3e-2 per dance;
  1889 reachable leg-frames off by more than 0.05; ``benchmarks/bench_bake.py``),
  which is why it is not the default.  Where both converge (aim run to 3000
  sweeps) they put the knee 0.005-0.02 units apart at the median; on the few percent of
  frames where they differ by more than 0.2 units the reach solution points the
  knee over the toes at least as well (median angle between the knee's bend
  direction and the foot: 9-26° reach, 6-36° aim).
* After each sweep the error |effector - goal| is compared with the best so
  far (saba): a frame stops when it is within ``tolerance`` or stops improving
  (it keeps its best state); the loop ends early once every frame has stopped.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import quat

#: The standard knee's range about its local X axis in raw MMD coordinates (radians).
KNEE_LIMITS_RAD = (-math.pi, -math.radians(0.5))
#: Error (MMD units) below which a frame counts as converged.
DEFAULT_TOLERANCE = 1e-5
#: A sweep must reduce the error by more than this (MMD units) for the frame to go on.
MIN_IMPROVEMENT = 1e-8

_TINY = 1e-12


@dataclass(frozen=True)
class CcdResult:
    """Result of :func:`solve_ccd` for N frames and L links.

    Attributes:
        rotations: (N, L, 4) solved local rotations (x, y, z, w), root link first.
        effector: (N, 3) world position of the effector after solving.
        error: (N,) distance from the effector to the goal (MMD units).
        sweeps: (N,) number of sweeps each frame ran before it stopped.
    """

    rotations: np.ndarray
    effector: np.ndarray
    error: np.ndarray
    sweeps: np.ndarray


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped into [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def hinge_angle_x(q: np.ndarray) -> np.ndarray:
    """Angle (radians, in [-π, π)) of the twist about +X contained in rotations ``q (..., 4)``."""
    q = np.asarray(q, dtype=float)
    return _wrap(2.0 * np.arctan2(q[..., 0], q[..., 3]))


def rotation_x(theta: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) turning by ``theta (...)`` radians about +X."""
    theta = np.asarray(theta, dtype=float)
    out = np.zeros(theta.shape + (4,))
    out[..., 0] = np.sin(0.5 * theta)
    out[..., 3] = np.cos(0.5 * theta)
    return out


# The solver works component-major: a quaternion array is (4, n), a vector array (3, n), so that
# every component is contiguous (quaternion products twice as fast as on (n, 4) views).  The
# formulas are :mod:`.quat`'s (its ``*_cm`` functions) and numpy's (np.cross, np.linalg.norm, np.sum over 3 or 4
# components), term for term, so the results are the same bits as the (n, 4) layout gives.

def _cm_norm(v: np.ndarray) -> np.ndarray:
    """Length (n,) of vectors (3, n) (as np.linalg.norm)."""
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _cm_rotation_x(theta: np.ndarray) -> np.ndarray:
    """:func:`rotation_x` component-major (4, n)."""
    out = np.zeros((4,) + theta.shape)
    out[0] = np.sin(0.5 * theta)
    out[3] = np.cos(0.5 * theta)
    return out


def _chain_fk(root_head, parent_rotation, rotations, offsets):
    """Heads (3, L, n), world rotations (4, L, n) of the links and the effector (3, n) of a chain,
    from root (3, n), parent (4, n), rotations (4, L, n), offsets (3, L, n) (component-major)."""
    heads = np.empty((3,) + rotations.shape[1:])
    worlds = np.empty(rotations.shape)
    heads[:, 0] = root_head
    return heads, worlds, _chain_fk_from(parent_rotation, rotations, offsets, heads, worlds, 0)


def _chain_fk_from(parent_rotation, rotations, offsets, heads, worlds, start: int) -> np.ndarray:
    """The chain's FK from link ``start`` on, the links before it as they are: updates
    ``heads[:, start + 1:]`` and ``worlds[:, start:]`` in place from ``heads[:, start]`` (the same
    products as a whole FK, so the same values) and returns the effector (3, n)."""
    w = parent_rotation if start == 0 else worlds[:, start - 1]
    p = heads[:, start]
    for l in range(start, rotations.shape[1]):
        w = quat.multiply_cm(w, rotations[:, l])
        heads[:, l] = p
        worlds[:, l] = w
        p = p + quat.rotate_cm(w, offsets[:, l])
    return p


def _effector(root_head, parent_rotation, rotations, offsets) -> np.ndarray:
    """The effector (N, 3) of the chain posed by ``rotations (N, L, 4)`` (root (N, 3), parent (N, 4),
    offsets (N, L, 3))."""
    cm = [np.ascontiguousarray(np.moveaxis(x, -1, 0)) for x in (root_head, parent_rotation)]
    _, _, eff = _chain_fk(cm[0], cm[1], np.ascontiguousarray(rotations.transpose(2, 1, 0)),
                             np.ascontiguousarray(offsets.transpose(2, 1, 0)))
    return eff.T


def _angle_between(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle (n,) between vectors u, v (3, n) and their cross product (3, n)."""
    cross = np.empty(np.broadcast_shapes(u.shape, v.shape))
    cross[0] = u[1] * v[2] - u[2] * v[1]
    cross[1] = u[2] * v[0] - u[0] * v[2]
    cross[2] = u[0] * v[1] - u[1] * v[0]
    return np.arctan2(_cm_norm(cross), u[0] * v[0] + u[1] * v[1] + u[2] * v[2]), cross


def _from_axis_angle(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """:func:`.quat.from_axis_angle` component-major: (4, n) from axes (3, n), angles (n,)."""
    n = _cm_norm(axis)
    unit = np.where(n > 1e-12, axis / np.maximum(n, 1e-12), 0.0)
    half = 0.5 * angle_rad
    out = np.empty((4,) + n.shape)
    out[:3] = unit * np.sin(half)
    out[3] = np.cos(half) * np.ones_like(n)
    return out


def _reach_angle(u: np.ndarray, v: np.ndarray, r: np.ndarray, current: np.ndarray,
                 lo: float, hi: float) -> np.ndarray:
    """Hinge angle θ in [lo, hi] making |u + Rx(θ)·v| as close to r as possible.

    u (3, N): the hinge's head seen from its parent link's head, in the parent
    link's frame; v (3, N): the effector seen from the hinge head, in the
    hinge's own frame; r (N,): the distance wanted.  |u + Rx(θ) v|² =
    |u|² + |v|² + 2 (u_x v_x + ρ_u ρ_v cos(θ + α_v - α_u)) with (ρ, α) the polar
    form of the YZ components; of the two roots the one (after clamping into
    the limits) with the smaller distance error wins, ties going to the root
    nearer the current angle.
    """
    rho_u = np.hypot(u[1], u[2])
    rho_v = np.hypot(v[1], v[2])
    base = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]) + (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) + 2.0 * u[0] * v[0]
    denom = 2.0 * rho_u * rho_v
    c = np.clip((r * r - base) / np.maximum(denom, _TINY), -1.0, 1.0)
    delta = np.arctan2(v[2], v[1]) - np.arctan2(u[2], u[1])
    a = np.arccos(c)
    # the six candidates (two roots, each shifted by -2π, 0, 2π) and their distance errors at once,
    # then taken in that order (the same arithmetic per candidate as one at a time)
    roots = np.stack([-delta - a, -delta + a])                                  # (2, N)
    cands = np.clip((roots[:, None] + np.array([-2.0 * math.pi, 0.0, 2.0 * math.pi])[None, :, None])
                    .reshape(6, -1), lo, hi)                                    # (6, N)
    errs = np.abs(np.sqrt(np.maximum(base + denom * np.cos(cands + delta), 0.0)) - r)
    off = np.abs(cands - current)
    best = current.copy()
    best_err = np.full(current.shape, np.inf)
    best_off = np.zeros(current.shape)                 # |best - current|
    for cand, err, o in zip(cands, errs, off):
        take = (err < best_err - 1e-12) | ((np.abs(err - best_err) <= 1e-12) & (o < best_off))
        best = np.where(take, cand, best)
        best_err = np.where(take, err, best_err)
        best_off = np.where(take, o, best_off)
    return np.where(denom > _TINY, best, current)


def solve_ccd(root_head: np.ndarray, parent_rotation: np.ndarray, local_rotations: np.ndarray,
              offsets: np.ndarray, goal: np.ndarray, *, iterations: int, unit_angle: float,
              hinge: tuple[bool, ...] | np.ndarray | None = None,
              hinge_limits: tuple[float, float] = KNEE_LIMITS_RAD,
              tolerance: float = DEFAULT_TOLERANCE, hinge_step: str = "reach") -> CcdResult:
    """Solve one serial IK chain for N frames, MMD-style (see the module docstring).

    Args:
        root_head: (N, 3) world position of link 0's head (fixed while solving).
        parent_rotation: (N, 4) world rotation of link 0's parent.
        local_rotations: (N, L, 4) keyed local rotations of the links, root first;
            the starting point of every frame.
        offsets: (L, 3) or (N, L, 3) rest offset from each link's head to the next
            head; the last one leads to the effector.
        goal: (N, 3) world position the effector should reach (the IK bone's head).
        iterations: maximum number of sweeps (MMD's loop count).
        unit_angle: MMD's per-step angle limit in radians; the k-th link from the
            effector may turn by at most ``unit_angle * (k + 1)`` per step.
        hinge: (L,) which links turn about their local X axis only (knees).
        hinge_limits: (low, high) range of a hinge's angle about X, radians.
        tolerance: effector-goal distance counted as converged (MMD units).
        hinge_step: "reach" (default) or "aim", the hinge update described in
            the module docstring.

    Returns:
        :class:`CcdResult` with the solved local rotations (hinge links exactly
        ``rotation_x(θ)``), the effector positions, errors and sweep counts.
    """
    local_rotations = np.asarray(local_rotations, dtype=float)
    n, L = local_rotations.shape[:2]
    root_head = np.asarray(root_head, dtype=float).reshape(n, 3)
    parent_rotation = np.asarray(parent_rotation, dtype=float).reshape(n, 4)
    goal = np.asarray(goal, dtype=float).reshape(n, 3)
    offsets = np.asarray(offsets, dtype=float)
    if offsets.ndim == 2:
        offsets = np.broadcast_to(offsets, (n, L, 3))
    if offsets.shape != (n, L, 3):
        raise ValueError(f"offsets must be ({L}, 3) or ({n}, {L}, 3), got {offsets.shape}")
    rotations, sweeps = solve_ccd_cm(root_head.T, parent_rotation.T, local_rotations.transpose(2, 1, 0),
                                     offsets.transpose(2, 1, 0), goal.T, iterations=iterations,
                                     unit_angle=unit_angle, hinge=hinge, hinge_limits=hinge_limits,
                                     tolerance=tolerance, hinge_step=hinge_step)
    rotations = np.ascontiguousarray(rotations.transpose(2, 1, 0))
    effector = _effector(root_head, quat.normalize(parent_rotation), rotations, offsets)
    return CcdResult(rotations, effector, np.linalg.norm(effector - goal, axis=-1), sweeps)


def solve_ccd_cm(root_head: np.ndarray, parent_rotation: np.ndarray, local_rotations: np.ndarray,
                 offsets: np.ndarray, goal: np.ndarray, *, iterations: int, unit_angle: float,
                 hinge=None, hinge_limits: tuple[float, float] = KNEE_LIMITS_RAD,
                 tolerance: float = DEFAULT_TOLERANCE, hinge_step: str = "reach"
                 ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`solve_ccd` on component-major arrays (the bake's layout; the same arithmetic):
    ``root_head (3, N)``, ``parent_rotation (4, N)``, ``local_rotations (4, L, N)``,
    ``offsets (3, L, N)`` (a broadcast view will do), ``goal (3, N)``.

    Returns ``(rotations (4, L, N), sweeps (N,))``: the solved local rotations and the sweeps run.
    """
    rotations = quat.normalize_cm(np.array(local_rotations, dtype=float))     # (4, L, n)
    L, n = rotations.shape[1:]
    root_head = np.asarray(root_head, dtype=float)
    parent_rotation = quat.normalize_cm(np.asarray(parent_rotation, dtype=float))
    goal = np.asarray(goal, dtype=float)
    offsets = np.asarray(offsets, dtype=float)
    if offsets.shape != (3, L, n):
        raise ValueError(f"offsets must be (3, {L}, {n}), got {offsets.shape}")
    offsets = np.ascontiguousarray(offsets)
    hinge = np.zeros(L, dtype=bool) if hinge is None else np.asarray(hinge, dtype=bool)
    if hinge.shape != (L,):
        raise ValueError(f"hinge must have one flag per link ({L}), got {hinge.shape}")
    if hinge_step not in ("reach", "aim"):
        raise ValueError(f"hinge_step must be 'reach' or 'aim', got {hinge_step!r}")
    lo, hi = float(hinge_limits[0]), float(hinge_limits[1])
    # link l (root first) is the (L-1-l)-th from the effector
    step_limit = [unit_angle * (L - l) for l in range(L)]

    theta = np.zeros((L, n))
    for l in np.flatnonzero(hinge):
        theta[l] = np.clip(_wrap(2.0 * np.arctan2(rotations[0, l], rotations[3, l])), lo, hi)   # hinge_angle_x
        rotations[:, l] = _cm_rotation_x(theta[l])

    out_sweeps = np.zeros(n, dtype=np.int64)
    if n == 0 or L == 0 or iterations <= 0:
        return rotations, out_sweeps

    # working set: the frames still iterating (compacted as frames stop)
    idx = np.arange(n)
    w_rot = np.ascontiguousarray(rotations)                          # (4, L, n)
    w_theta = theta                                                  # (L, n)
    w_root, w_par, w_goal = root_head.copy(), parent_rotation.copy(), goal.copy()
    w_off = offsets                                                  # (3, L, n)
    best_rot = w_rot.copy()
    best = np.full(n, np.inf)
    fk = None                      # the chain's FK of the current state, when known
    for sweep in range(iterations):
        for l in range(L - 1, -1, -1):
            if fk is None:
                heads, worlds, eff = _chain_fk(w_root, w_par, w_rot, w_off)
            elif l < L - 1:                # link l + 1 turned: the links from it on move
                heads, worlds, _ = fk
                eff = _chain_fk_from(w_par, w_rot, w_off, heads, worlds, l + 1)
            else:
                heads, worlds, eff = fk
            fk = (heads, worlds, eff)
            inv = quat.conjugate_cm(worlds[:, l])
            e_loc = quat.rotate_cm(inv, eff - heads[:, l])
            limit = step_limit[l]
            if hinge[l] and hinge_step == "reach" and l > 0:
                target_theta = _reach_angle(w_off[:, l - 1], e_loc, _cm_norm(w_goal - heads[:, l - 1]),
                                            w_theta[l], lo, hi)
                phi = np.clip(target_theta - w_theta[l], -limit, limit)
                w_theta[l] = np.clip(w_theta[l] + phi, lo, hi)
                w_rot[:, l] = _cm_rotation_x(w_theta[l])
                continue
            t_loc = quat.rotate_cm(inv, w_goal - heads[:, l])
            if hinge[l]:
                if sweep == 0:
                    ang, _ = _angle_between(e_loc, t_loc)
                    phi = -np.minimum(ang, limit)
                else:
                    t_yz = np.hypot(t_loc[1], t_loc[2])
                    e_yz = np.hypot(e_loc[1], e_loc[2])
                    phi = _wrap(np.arctan2(t_loc[2], t_loc[1]) - np.arctan2(e_loc[2], e_loc[1]))
                    phi = np.where((t_yz > _TINY) & (e_yz > _TINY), np.clip(phi, -limit, limit), 0.0)
                w_theta[l] = np.clip(w_theta[l] + phi, lo, hi)
                w_rot[:, l] = _cm_rotation_x(w_theta[l])
            else:
                ang, cross = _angle_between(e_loc, t_loc)
                ang = np.where(_cm_norm(cross) > _TINY, np.minimum(ang, limit), 0.0)
                step = _from_axis_angle(cross, ang)
                w_rot[:, l] = quat.normalize_cm(quat.multiply_cm(w_rot[:, l], step))
        fk = _chain_fk(w_root, w_par, w_rot, w_off)      # (also the next sweep's first FK)
        err = _cm_norm(fk[2] - w_goal)
        prev = best[idx]
        better = err < prev
        keep_going = better & (err > tolerance) & (err < prev - MIN_IMPROVEMENT)
        # frames that improved store their state; the others keep their best one
        sel = idx[better]
        best_rot[:, :, sel] = w_rot[:, :, better]
        best[sel] = err[better]
        out_sweeps[idx] = sweep + 1
        if not keep_going.all():
            idx = idx[keep_going]
            if idx.size == 0:
                break
            w_rot, w_theta = w_rot[:, :, keep_going], w_theta[:, keep_going]
            w_root, w_par = w_root[:, keep_going], w_par[:, keep_going]
            w_off, w_goal = w_off[:, :, keep_going], w_goal[:, keep_going]
            fk = (fk[0][:, :, keep_going], fk[1][:, :, keep_going], fk[2][:, keep_going])
    return best_rot, out_sweeps
