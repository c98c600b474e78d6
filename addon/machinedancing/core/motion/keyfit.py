# SPDX-License-Identifier: GPL-3.0-or-later
"""Fitting MMD bezier easing curves to sampled motion, for many segments at once.

Between two keys MMD eases each channel with a cubic bezier from (0, 0) to
(1, 1) whose control points (x1, y1), (x2, y2) are bytes 0..127 / 127 (see
:mod:`.curves`): for the linear progress ``u`` through the segment it solves
``Bx(s) = u`` and takes ``E(u) = By(s)``.  A *fit problem* is one channel of one
segment: samples ``(u_j, target_j, weight_j)`` of the eased parameter the motion
needs (the caller turns positions and rotations into such targets, see
:mod:`.keyreduce`).  :func:`fit_ease` solves many problems in one batch:

1. the y controls by linear least squares with x at (1/3, 2/3), where s = u;
2. a few Levenberg-Marquardt steps on all four controls (the Jacobian of
   E(u) = By(s(u)) through ``ds/dx = -b(s) / Bx'(s)``), each control kept in
   [0, 1], a step kept only when it lowers the problem's weighted error;
3. for MMD, x rounded to the byte grid, y refitted with x fixed, then rounded.

Samples are flattened over problems: ``problem (M,)`` (non-decreasing, every
problem in 0..P-1 has at least one sample), ``u (M,)`` in (0, 1).

Blender plays a quaternion F-curve component by component: with keys q_a, q_b
and parameter t it shows ``normalize(lerp(q_a, q_b, t))``, which is MMD's
``slerp(q_a, q_b, e)`` when ``t = nlerp_parameter(e, θ)``.
:func:`nlerp_y_controls` fits, per segment and with the x controls kept (the
timing), the y controls whose t follows that, at every whole and half frame; it
is what VMD import uses to turn MMD curves into F-curve handles, and what the key
reduction checks so that a reduced dance needs no extra keys in Blender.
"""
from __future__ import annotations

import numpy as np

from .curves import bezier_parameter

__all__ = ["bezier_y", "bezier_dy", "fit_y_only", "chord_start", "fit_ease", "eased_by_problem", "fit_y_controls",
           "nlerp_parameter", "slerp_parameter", "segment_samples", "segment_parameters", "nlerp_y_controls", "LINEAR_CONTROLS"]

#: MMD's linear curve (20, 20, 107, 107) in unit-square units.
LINEAR_CONTROLS = np.array([20.0, 20.0, 107.0, 107.0]) / 127.0
_RIDGE = 1e-6          # pull of the y fit towards its prior (keeps 1-sample problems determined)
#: Blender handles of MMD rotation segments up to this many frames long are fitted at the half
#: frames too (longer ones at every frame).
HALF_FRAMES_UP_TO = 3
_LM_ITERATIONS = 4    # Levenberg-Marquardt steps for every problem
_LM_MORE = 4          # more for the problems near their tolerance
_NEWTON_STEPS = 2      # warm-started steps of the inner Bx(s) = u solve per LM iteration


def bezier_y(s: np.ndarray, y1: np.ndarray, y2: np.ndarray) -> np.ndarray:
    """``By(s) = 3 (1-s)² s y1 + 3 (1-s) s² y2 + s³`` (broadcast)."""
    return ((1.0 + 3.0 * y1 - 3.0 * y2) * s + (3.0 * y2 - 6.0 * y1)) * s * s + 3.0 * y1 * s


def bezier_dy(s: np.ndarray, y1: np.ndarray, y2: np.ndarray) -> np.ndarray:
    """``dBy/ds`` (broadcast)."""
    return (3.0 * (1.0 + 3.0 * y1 - 3.0 * y2) * s + 2.0 * (3.0 * y2 - 6.0 * y1)) * s + 3.0 * y1


def _problem_sums(columns: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Sums ``(P, C)`` of ``columns (M, C)`` over each problem's samples (contiguous, non-empty)."""
    return np.add.reduceat(columns, starts, axis=0)


def _starts(problem: np.ndarray, n: int) -> np.ndarray:
    starts = np.searchsorted(problem, np.arange(n))
    if n and (np.any(np.diff(np.append(starts, problem.shape[0])) <= 0)):
        raise ValueError("every fit problem needs at least one sample, in problem order")
    return starts


def fit_y_controls(problem: np.ndarray, s: np.ndarray, target: np.ndarray, weight: np.ndarray,
                   prior: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Weighted least-squares y1, y2 ``(P, 2)`` with By(s) ≈ target, gently pulled to ``prior (P, 2)``."""
    a = 3.0 * (1.0 - s) ** 2 * s
    b = 3.0 * (1.0 - s) * s * s
    r = target - s ** 3
    sums = _problem_sums(np.stack([weight * a * a, weight * a * b, weight * b * b,
                                   weight * a * r, weight * b * r], axis=-1), starts)
    scale = np.maximum(sums[:, 0] + sums[:, 2], 1e-300)
    ridge = _RIDGE * scale
    saa, sab, sbb = sums[:, 0] + ridge, sums[:, 1], sums[:, 2] + ridge
    sar = sums[:, 3] + ridge * prior[:, 0]
    sbr = sums[:, 4] + ridge * prior[:, 1]
    det = saa * sbb - sab * sab
    det = np.where(det > 0.0, det, 1.0)
    y = np.stack([(sar * sbb - sab * sbr) / det, (saa * sbr - sab * sar) / det], axis=-1)
    empty = (sums[:, 0] + sums[:, 2]) <= 0.0
    y[empty] = prior[empty]
    return y


def _newton_parameter(u, x1, x2, s):
    """A few Newton steps towards Bx(s) = u from ``s``, kept in [0, 1] (the LM inner solve)."""
    ax, bx, cx = 1.0 + 3.0 * x1 - 3.0 * x2, 3.0 * x2 - 6.0 * x1, 3.0 * x1
    for _ in range(_NEWTON_STEPS):
        f = ((ax * s + bx) * s + cx) * s - u
        d = (3.0 * ax * s + 2.0 * bx) * s + cx
        s = np.clip(s - f / np.maximum(d, 1e-6), 0.0, 1.0)
    return s


def _cost_terms(u, target, c, s):
    """(residual, Jacobian (M, 4), Bx'(s)) of E(u) - target at controls ``c (M, 4)`` and parameters s."""
    x1, y1, x2, y2 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
    b1 = 3.0 * (1.0 - s) ** 2 * s
    b2 = 3.0 * (1.0 - s) * s * s
    dx = bezier_dy(s, x1, x2)
    dy = bezier_dy(s, y1, y2)
    r = bezier_y(s, y1, y2) - target
    ratio = -dy / np.maximum(dx, 1e-6)
    jac = np.stack([ratio * b1, b1, ratio * b2, b2], axis=-1)
    return r, jac


def _prepare(problem, u, target, weight, n):
    problem = np.asarray(problem, dtype=np.int64)
    return (problem, np.asarray(u, dtype=float), np.asarray(target, dtype=float),
            np.asarray(weight, dtype=float), _starts(problem, n))


def fit_y_only(problem: np.ndarray, u: np.ndarray, target: np.ndarray, weight: np.ndarray, n: int, *,
               quantize: bool = True, x: tuple[float, float] = (1.0 / 3.0, 2.0 / 3.0)
               ) -> tuple[np.ndarray, np.ndarray]:
    """Controls ``(n, 4)`` with x fixed (default 1/3, 2/3: s = u; rounded to bytes when
    quantized) and least-squares y.

    The cheap first try of a fit (see :func:`fit_ease` for the arguments).  Returns the
    controls and the eased parameter ``E (M,)`` they give at the samples.
    """
    problem, u, target, weight, starts = _prepare(problem, u, target, weight, n)
    c = np.empty((n, 4))
    c[:, 0], c[:, 2] = (np.round(np.array(x) * 127.0) / 127.0) if quantize else x
    if quantize or tuple(x) != (1.0 / 3.0, 2.0 / 3.0):
        s = bezier_parameter(u, c[problem, 0], c[problem, 2], start=u)
    else:
        s = u
    prior = np.broadcast_to(np.array([1.0 / 3.0, 2.0 / 3.0]), (n, 2))
    y = np.clip(fit_y_controls(problem, s, target, weight, prior, starts), 0.0, 1.0)
    if quantize:
        y = np.round(y * 127.0) / 127.0
    c[:, 1], c[:, 3] = y[:, 0], y[:, 1]
    return c, bezier_y(s, c[problem, 1], c[problem, 3])


def chord_start(problem: np.ndarray, u: np.ndarray, target: np.ndarray, n: int) -> np.ndarray:
    """Controls ``(n, 4)`` of the bezier through the points (u, target) of each problem, placed by
    chord length: s_j is the share of the polyline (0, 0), (u_j, target_j)..., (1, 1) up to point j,
    and both coordinates are fitted by least squares at those s (a start for :func:`fit_ease` that
    sees where a sharp ease turns).  Clipped to [0, 1]."""
    problem, u, target, _, starts = _prepare(problem, u, target, np.ones_like(u), n)
    du = np.diff(u, prepend=0.0)
    de = np.diff(target, prepend=0.0)
    du[starts], de[starts] = u[starts], target[starts]            # from (0, 0) at each problem's start
    step = np.hypot(du, de)
    run = np.cumsum(step)
    before = np.repeat(run[starts] - step[starts], np.diff(np.append(starts, u.shape[0])))
    last = np.append(starts[1:], u.shape[0]) - 1
    total = run[last] - (run[starts] - step[starts]) + np.hypot(1.0 - u[last], 1.0 - target[last])
    s = (run - before) / np.repeat(total, np.diff(np.append(starts, u.shape[0])))
    prior = np.broadcast_to(np.array([1.0 / 3.0, 2.0 / 3.0]), (n, 2))
    ones = np.ones_like(u)
    x = fit_y_controls(problem, s, u, ones, prior, starts)
    y = fit_y_controls(problem, s, target, ones, prior, starts)
    return np.clip(np.stack([x[:, 0], y[:, 0], x[:, 1], y[:, 1]], axis=-1), 0.0, 1.0)


def fit_ease(problem: np.ndarray, u: np.ndarray, target: np.ndarray, weight: np.ndarray, n: int, *,
             quantize: bool = True, start: np.ndarray | None = None,
             near: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Controls ``(n, 4)`` x1, y1, x2, y2 in [0, 1] whose eased parameter fits each problem's targets.

    Args:
        problem: (M,) problem of each sample, non-decreasing; each of 0..n-1 has samples.
        u: (M,) linear progress in (0, 1); target: (M,) the eased parameter wanted;
        weight: (M,) >= 0 (squared units of the physical error per unit of E).
        n: number of problems.
        quantize: round to MMD's byte grid (multiples of 1/127); else continuous.
        start: (n, 4) controls to start from (default: :func:`fit_y_only`'s).
        near: (n,) weighted squared errors below which a problem gets :data:`_LM_MORE` more
            steps after the first :data:`_LM_ITERATIONS` (None: none does).

    Returns:
        ``(controls (n, 4), E (M,))``: the controls minimise the weighted squared error (not
        the worst one: callers check their tolerance on E) and E is their eased parameter.
    """
    problem, u, target, weight, starts = _prepare(problem, u, target, weight, n)
    if n == 0:
        return np.zeros((0, 4)), np.zeros(0)
    first = (fit_y_only(problem, u, target, weight, n, quantize=False)[0] if start is None
             else np.clip(np.array(start, dtype=float), 0.0, 1.0))
    c, s = _levenberg_marquardt(problem, u, target, weight, n, starts, first, near)
    if not quantize:
        s = bezier_parameter(u, c[problem, 0], c[problem, 2], start=s)
        return c, bezier_y(s, c[problem, 1], c[problem, 3])
    c[:, [0, 2]] = np.round(c[:, [0, 2]] * 127.0) / 127.0
    s = bezier_parameter(u, c[problem, 0], c[problem, 2], start=s)
    y = fit_y_controls(problem, s, target, weight, c[:, [1, 3]], starts)
    c[:, [1, 3]] = np.round(np.clip(y, 0.0, 1.0) * 127.0) / 127.0
    return c, bezier_y(s, c[problem, 1], c[problem, 3])


def _levenberg_marquardt(problem, u, target, weight, n, starts, c, near):
    """Continuous LM from controls ``c (n, 4)``: :data:`_LM_ITERATIONS` steps for every problem,
    up to :data:`_LM_MORE` more for those whose cost is below ``near (n,)``.
    Returns (controls, s (M,))."""
    c = c.copy()
    s = bezier_parameter(u, c[problem, 0], c[problem, 2], start=u)
    r, jac = _cost_terms(u, target, c[problem], s)
    cost = _problem_sums((weight * r * r)[:, None], starts)[:, 0]
    lam = np.full(n, 1e-3)
    for _ in range(_LM_ITERATIONS):
        c, s, r, jac, cost, lam = _lm_step(problem, u, target, weight, n, starts, c, s, r, jac, cost, lam)
    going = np.flatnonzero((cost < near) & (cost > 1e-12)) if near is not None else np.zeros(0, int)
    if going.shape[0]:
        renumber = np.full(n, -1)
        renumber[going] = np.arange(going.shape[0])
        mask = renumber[problem] >= 0
        p2 = renumber[problem[mask]]
        args = (p2, u[mask], target[mask], weight[mask], going.shape[0], _starts(p2, going.shape[0]))
        c2, s2, r2, j2, cost2, lam2 = c[going], s[mask], r[mask], jac[mask], cost[going], lam[going]
        for _ in range(_LM_MORE):
            c2, s2, r2, j2, cost2, lam2 = _lm_step(*args, c2, s2, r2, j2, cost2, lam2)
        c[going], s[mask] = c2, s2
    return c, s


_EYE4 = np.eye(4)
_UPPER4 = np.triu_indices(4)      # (built once: np.triu_indices costs ~0.1 ms a call)


def _lm_step(problem, u, target, weight, n, starts, c, s, r, jac, cost, lam):
    """One projected Levenberg-Marquardt step of every problem; a step is kept where it lowers the cost."""
    eye, upper = _EYE4, _UPPER4
    wj = weight[:, None] * jac
    cols = [wj[:, i] * jac[:, j] for i, j in zip(*upper)] + [wj[:, i] * r for i in range(4)]
    sums = _problem_sums(np.stack(cols, axis=-1), starts)
    a = np.empty((n, 4, 4))
    a[:, upper[0], upper[1]] = sums[:, :10]
    a[:, upper[1], upper[0]] = sums[:, :10]
    g = sums[:, 10:]
    # controls on a bound that the gradient pushes outwards stay there (projected steps)
    held = ((c <= 0.0) & (g > 0.0)) | ((c >= 1.0) & (g < 0.0))
    free = (~held).astype(float)
    a = a * free[:, :, None] * free[:, None, :] + held[:, :, None] * eye
    g = g * free
    diag = np.einsum("pii->pi", a)
    damp = (lam[:, None] * diag + 1e-12 * (diag.sum(-1) + 1e-30)[:, None])[:, :, None] * eye
    step = np.linalg.solve(a + damp, -g[:, :, None])[:, :, 0] * free
    trial = np.clip(c + step, 0.0, 1.0)
    s_trial = _newton_parameter(u, trial[problem, 0], trial[problem, 2], s)
    r_trial, jac_trial = _cost_terms(u, target, trial[problem], s_trial)
    cost_trial = _problem_sums((weight * r_trial * r_trial)[:, None], starts)[:, 0]
    better = cost_trial < cost
    c = np.where(better[:, None], trial, c)
    cost = np.where(better, cost_trial, cost)
    lam = np.where(better, lam * 0.3, lam * 10.0)
    take = better[problem]
    s = np.where(take, s_trial, s)
    r = np.where(take, r_trial, r)
    jac = np.where(take[:, None], jac_trial, jac)
    return c, s, r, jac, cost, lam


def eased_by_problem(controls: np.ndarray, problem: np.ndarray, u: np.ndarray) -> np.ndarray:
    """MMD's eased parameter ``(M,)`` of each sample under its problem's ``controls (P, 4)`` (unit units)."""
    c = controls[problem]
    return bezier_y(bezier_parameter(u, c[:, 0], c[:, 2]), c[:, 1], c[:, 3])


# ----------------------------------------------------------------------------- Blender's component-wise playback

def nlerp_parameter(e: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The nlerp parameter reaching slerp's rotation at ``e`` between unit quaternions ``theta``
    apart (radians, in quaternion space): ``sin eθ / (sin eθ + sin (1-e)θ)``."""
    small = theta < 1e-6
    p = np.where(small, 1.0, theta)
    a, b = np.sin(e * p), np.sin((1.0 - e) * p)
    return np.where(small, e, a / np.maximum(a + b, 1e-300))


def slerp_parameter(t: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Inverse of :func:`nlerp_parameter`: ``atan2(t sin θ, 1 - t + t cos θ) / θ``."""
    small = theta < 1e-6
    p = np.where(small, 1.0, theta)
    return np.where(small, t, np.arctan2(t * np.sin(p), 1.0 - t + t * np.cos(p)) / p)


def segment_samples(lengths: np.ndarray, steps=2) -> tuple[np.ndarray, np.ndarray]:
    """Samples strictly inside segments of ``lengths (S,)`` frames (>= 1): every whole and half
    frame (``steps`` 2) or every whole frame (1); ``steps`` may differ per segment ``(S,)``.

    Returns ``(segment (M,), u (M,))``: steps L - 1 samples per segment, u = j / (steps L).
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    per = np.broadcast_to(np.asarray(steps, dtype=np.int64), lengths.shape) * lengths
    counts = per - 1
    seg = np.repeat(np.arange(lengths.shape[0]), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    j = np.arange(seg.shape[0]) - first + 1
    return seg, j / per[seg].astype(float)


def segment_parameters(lengths: np.ndarray, x1: np.ndarray, x2: np.ndarray, steps=2
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`segment_samples` with the curve parameter s solving ``Bx(s) = u`` at each sample,
    for the x controls ``x1, x2 (S,)`` of each segment.  Segments whose x controls are MMD bytes
    (multiples of 1/127) and that share them, their length and steps (MMD curves repeat: most
    are the linear 20, 107) are solved once.

    Returns ``(segment (M,), u (M,), s (M,))``.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    x1 = np.asarray(x1, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    steps = np.broadcast_to(np.asarray(steps, dtype=np.int64), lengths.shape)
    seg, u = segment_samples(lengths, steps)
    s = np.empty_like(u)
    b1, b2 = np.rint(x1 * 127.0), np.rint(x2 * 127.0)
    on_grid = (b1 / 127.0 == x1) & (b2 / 127.0 == x2)
    counts = steps * lengths - 1
    first = np.cumsum(counts) - counts
    local = np.arange(seg.shape[0]) - first[seg]
    if np.any(on_grid):
        code = ((b1.astype(np.int64) * 128 + b2.astype(np.int64)) * 4 + steps) * (1 << 32) + lengths
        code = np.where(on_grid, code, -1)
        uniq, pick, inverse = np.unique(code, return_index=True, return_inverse=True)
        keep = uniq >= 0
        rep = pick[keep]                                          # one segment per distinct curve
        useg, uu = segment_samples(lengths[rep], steps[rep])
        us = bezier_parameter(uu, x1[rep][useg], x2[rep][useg])
        ufirst = np.cumsum(counts[rep]) - counts[rep]
        slot = np.full(uniq.shape[0], -1)
        slot[np.flatnonzero(keep)] = np.arange(rep.shape[0])
        row = slot[inverse.reshape(-1)][seg]
        grid_sample = row >= 0
        s[grid_sample] = us[ufirst[row[grid_sample]] + local[grid_sample]]
    else:
        grid_sample = np.zeros(seg.shape[0], dtype=bool)
    rest = ~grid_sample
    if np.any(rest):
        s[rest] = bezier_parameter(u[rest], x1[seg[rest]], x2[seg[rest]])
    return seg, u, s


def nlerp_y_controls(lengths: np.ndarray, theta: np.ndarray, controls: np.ndarray, *, worst: bool = True
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """Y controls for Blender's component-wise quaternion playback of MMD slerp segments.

    Args:
        lengths: (S,) segment lengths in frames (>= 1).
        theta: (S,) angle between each segment's two unit key quaternions (quaternion space,
            radians, at most π/2 on the shorter arc).
        controls: (S, 4) the MMD curve x1, y1, x2, y2 (unit units) of each segment.

    Returns:
        ``y (S, 2)``: y1, y2 with which a bezier F-curve having the MMD x controls follows
        slerp's rotation best (least squares at every frame inside, and every half frame of
        segments up to :data:`HALF_FRAMES_UP_TO` frames long, where the whole frames are too few),
        and ``worst (S,)``: the largest rotation angle (radians) between the two playbacks there
        (None when ``worst`` is False: not computed, for a caller that checks the curves itself).
    """
    controls = np.asarray(controls, dtype=float)
    theta = np.asarray(theta, dtype=float)
    S = controls.shape[0]
    if S == 0:
        return np.zeros((0, 2)), np.zeros(0)
    lengths = np.asarray(lengths, dtype=np.int64)
    steps = np.where(lengths <= HALF_FRAMES_UP_TO, 2, 1)
    seg, u, s = segment_parameters(lengths, controls[:, 0], controls[:, 2], steps)
    c = controls[seg]
    e = bezier_y(s, c[:, 1], c[:, 3])
    th = theta[seg]
    t = nlerp_parameter(e, th)
    starts = np.searchsorted(seg, np.arange(S))
    y = fit_y_controls(seg, s, t, np.ones_like(s), controls[:, [1, 3]], starts)
    if not worst:
        return y, None
    t_fit = bezier_y(s, y[seg, 0], y[seg, 1])
    err = 2.0 * th * np.abs(slerp_parameter(t_fit, th) - e)
    return y, np.maximum.reduceat(err, starts)
