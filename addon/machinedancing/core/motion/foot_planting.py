# SPDX-License-Identifier: GPL-3.0-or-later
"""Planting the feet of a pose sequence: the lowest sole on the floor, a standing foot held where
it landed, the legs solved by MMD's leg IK (:mod:`.ik`), the upper body untouched.

:func:`plant_feet` takes poses ``(T, 79)`` and

1. shifts the centre vertically by :func:`.foot_contact.floor_offsets` (the lowest sole point on
   the floor at every frame: no sinking, no floating);
2. finds the contacts of the four sole points (:func:`.foot_contact.detect_contacts`, or takes them);
3. smooths the centre's horizontal path where no sole point stands (:func:`smooth_centre`: the body
   does not lurch while both feet glide, what EDGE's PFC counts);
4. per foot, moves the IK goals of its ankle (足ＩＫ) and toe (つま先ＩＫ) off the motion's own
   points by a correction that holds a standing point where it landed (:func:`foot_goals`);
5. where no sole point is held, between two frames where one is, moves the body onto a path that
   needs no push (:func:`.centre_flight.flight_offsets`: constant horizontal velocity, never
   accelerating upward, never lower than before), its free feet's goals with it: nothing pushes a
   body no foot supports, what EDGE's PFC counts;
6. solves the leg chains (足, ひざ → 足首 on the ankle goal; 足首 → つま先 on the toe goal) with
   the project's MMD-style CCD from the pose's own leg rotations, on every frame (what MMD plays
   with the legs' IK on), and writes 足, ひざ and 足首 back.

The rotations of every other bone (上半身 and above, 下半身, the arms) are the input's; the centre
moves vertically, and horizontally only where no sole point stands.

Goals (per foot, the ankle's correction F and the toe's G, vectors added to the shifted motion's
own ankle and toe):

* ankle standing: F = P_a - ankle(t), P_a where the ankle landed (its corrected position on the
  frame the contact starts, so the foot lands without a jump);
* toe standing, ankle not (heel up): F = P_t - toe(t), the foot turning about its planted toe;
* neither: F = 0; the toe follows the foot (G = F) unless it stands itself (G = P_t - toe(t)).

A hold goes at most :data:`MAX_HOLD_OFFSET` (horizontally) off the motion's own point: where it would
go further (a foot the motion slides on while its ankle and toe stand in turn never lifts, and its
hold would carry on for seconds), the stance ends there, the foot's two points are free for
:data:`BLEND_FRAMES` + 1 frames, and then land anew on the foot's own path.

Where a rule changes other than by a point landing (a lift-off, a heel raised or lowered while the
toe stands), the change is spread over :data:`BLEND_FRAMES` frames by a cubic Hermite term that
starts at the difference in value and velocity and ends at zero with zero velocity, so the goals
have neither jumps nor kinks in speed; a landing point is held exactly from its first frame.
Goals never go below their floor level.

Shapes: T frames; soles ``(T, 4, 3)`` in :data:`.foot_contact.SOLE_POINTS` order (left ankle,
left toe, right ankle, right toe); goals ``(T, 2, 3)`` per foot (left, right), MMD units.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import centre_flight, foot_contact, ik, quat
from .skeleton import POSE_DIM, POSE_ROTATION_BONES, STANDARD, pose_rotation_slice

__all__ = ["BLEND_FRAMES", "MAX_HOLD_OFFSET", "FEET", "LEG_BONES", "PlantedFeet", "plant_feet", "smooth_centre", "foot_goals",
           "solve_legs"]

#: Frames (at 30 fps) over which a change of goal rule is blended in.
BLEND_FRAMES = 6
#: A standing foot is held at most this far (MMD units, horizontally) off the motion's own path; where
#: the hold would go further the stance ends and the foot steps back onto its path (fitted leaving one
#: song out, ``training/planting_fit.py``).
MAX_HOLD_OFFSET = 3.0
#: Per foot: (ankle IK bone, toe IK bone, thigh, knee, ankle, toe) of the standard skeleton.
FEET = (("左足ＩＫ", "左つま先ＩＫ", "左足", "左ひざ", "左足首", "左つま先"),
        ("右足ＩＫ", "右つま先ＩＫ", "右足", "右ひざ", "右足首", "右つま先"))
#: The pose bones the legs' IK turns (the rest of a pose is never changed).
LEG_BONES = tuple(name for foot in FEET for name in foot[2:5])

#: The leg keeps this much (MMD units) short of straight where the centre goes down for a held foot ...
REACH_MARGIN = 0.05
#: ... spread over this many frames (at 30 fps) either side.
REACH_SMOOTH_FRAMES = 5

#: Where no sole point stands the centre's horizontal path is smoothed by a Gaussian of this σ
#: (frames at 30 fps; fitted leaving one song out with the contact speed and the hold's limit,
#: ``training/planting_fit.py``) ...
CENTRE_SMOOTH_FRAMES = 4.5
#: ... blended in over this many frames (at 30 fps) before and after.
CENTRE_SMOOTH_MARGIN = 8

_FREE, _ANKLE, _TOE = 0, 1, 2


@dataclass(frozen=True)
class PlantedFeet:
    """What :func:`plant_feet` made.

    Attributes:
        pose: (T, 79) the planted poses (float64).
        contacts: (T, 4) bool, the sole points held standing (:data:`.foot_contact.SOLE_POINTS` order):
            the contacts found or given, less where a stance was ended at :data:`MAX_HOLD_OFFSET`.
        ankle_goals, toe_goals: (T, 2, 3) the goals the IK was given, per foot (left, right).
        ankles, toes: (T, 2, 3) where the solved legs put the ankles and toes (the goals, where the
            leg reaches): what 足ＩＫ and つま先ＩＫ key for MMD to play the same legs.
        floor_offset: (T,) the centre's vertical shift (the floor, the legs' reach and the flight).
        ik_start: (T, 79) the poses the legs' IK started from (the input with the centre shifted):
            its leg rotations are what an IK-keyed dance keys on 足, ひざ and 足首 for MMD's solve to
            start from, so that MMD finds the planted legs again.
    """

    pose: np.ndarray
    contacts: np.ndarray
    ankle_goals: np.ndarray
    toe_goals: np.ndarray
    ankles: np.ndarray
    toes: np.ndarray
    floor_offset: np.ndarray
    ik_start: np.ndarray


def plant_feet(pose, fps: float = 30.0, *, contacts=None, flight: bool = True) -> PlantedFeet:
    """Plant the feet of poses ``(T, 79)`` sampled at ``fps`` (see the module docstring).

    Args:
        pose: (T, 79) センター position + 19 quaternions.
        fps: frames per second of the poses.
        contacts: (T, 4) bool contacts to use instead of detecting them on the floor-shifted motion.
        flight: where no sole point is held, the centre on a path that needs no push
            (:func:`.centre_flight.flight_offsets`); False leaves it where the steps before put it.

    Returns:
        :class:`PlantedFeet`.
    """
    pose = np.array(pose, dtype=float)
    if pose.ndim != 2 or pose.shape[1] != POSE_DIM or pose.shape[0] < 1:
        raise ValueError(f"pose must be (T, {POSE_DIM}) with T >= 1, got {pose.shape}")
    soles = foot_contact.sole_points(STANDARD.joints_from_pose(pose))
    offset = foot_contact.floor_offsets(soles)
    pose[:, 1] += offset
    soles[..., 1] += offset[:, None]
    blend = max(1, int(round(BLEND_FRAMES * fps / 30.0)))
    if contacts is None:
        contacts = foot_contact.detect_contacts(soles, fps)
    contacts = np.asarray(contacts, dtype=bool)
    if contacts.shape != soles.shape[:2]:
        raise ValueError(f"contacts must be {soles.shape[:2]}, got {contacts.shape}")
    smoothed = smooth_centre(pose, contacts, fps)
    soles[..., [0, 2]] += (smoothed[:, [0, 2]] - pose[:, [0, 2]])[:, None]      # (the body moves with the centre)
    pose = smoothed
    ankle_goals, toe_goals, held = foot_goals(soles, contacts, blend_frames=blend)
    drop = reach_drop(pose, ankle_goals, fps)
    pose[:, 1] -= drop
    lift = np.zeros((pose.shape[0], 3))
    if flight:
        lift = centre_flight.flight_offsets(pose[:, :3], ~held.any(axis=1))
        pose[:, :3] += lift                         # the body moves, its free feet with it
        ankle_goals += lift[:, None]
        toe_goals += lift[:, None]
    planted, ankles, toes = solve_legs(pose, ankle_goals, toe_goals)
    return PlantedFeet(pose=planted, contacts=held, ankle_goals=ankle_goals, toe_goals=toe_goals,
                       ankles=ankles, toes=toes, floor_offset=offset - drop + lift[:, 1], ik_start=pose)


def smooth_centre(pose, contacts, fps: float = 30.0) -> np.ndarray:
    """Poses ``(T, 79)`` whose centre's horizontal path is smoothed (a Gaussian of
    :data:`CENTRE_SMOOTH_FRAMES`) where no sole point stands (``contacts (T, 4)``), blended in and out
    over :data:`CENTRE_SMOOTH_MARGIN` frames; elsewhere, and every rotation, as they were."""
    pose = np.asarray(pose, dtype=float)
    free = ~np.asarray(contacts, dtype=bool).any(axis=1)
    if not free.any() or CENTRE_SMOOTH_FRAMES <= 0:
        return pose.copy()
    from scipy.ndimage import gaussian_filter1d, maximum_filter1d, uniform_filter1d

    k = 2 * max(1, int(round(CENTRE_SMOOTH_MARGIN * fps / 30.0))) + 1
    weight = uniform_filter1d(maximum_filter1d(free.astype(float), k), k)
    smoothed = gaussian_filter1d(pose[:, [0, 2]], CENTRE_SMOOTH_FRAMES * fps / 30.0, axis=0, mode="nearest")
    out = pose.copy()
    out[:, [0, 2]] += weight[:, None] * (smoothed - pose[:, [0, 2]])
    return out


def _leg_reach() -> float:
    """The standard leg's reach from the thigh's head to the ankle (MMD units), less :data:`REACH_MARGIN`."""
    h = STANDARD.rest_heads
    thigh, knee, ankle = (STANDARD.index(n) for n in FEET[0][2:5])
    return float(np.linalg.norm(h[knee] - h[thigh]) + np.linalg.norm(h[ankle] - h[knee])) - REACH_MARGIN


def reach_drop(pose, ankle_goals, fps: float = 30.0) -> np.ndarray:
    """(T,) how far (MMD units, >= 0) the centre of poses ``(T, 79)`` must go down for both legs to
    reach ``ankle_goals (T, 2, 3)``: a standing foot held where it landed while the body moves on
    would otherwise pull its leg straight and slide.  The need of each frame, spread by a running
    maximum and then a running mean over :data:`REACH_SMOOTH_FRAMES` either side (so every frame goes
    down at least as far as it needs, and the centre's path stays smooth)."""
    joints = STANDARD.joints_from_pose(pose)
    reach = _leg_reach()
    need = np.zeros(joints.shape[0])
    for side, names in enumerate(FEET):
        d = ankle_goals[:, side] - joints[:, STANDARD.index(names[2])]
        horizontal = np.minimum(np.hypot(d[:, 0], d[:, 2]), reach)
        need = np.maximum(need, -d[:, 1] - np.sqrt(reach * reach - horizontal * horizontal))
    need = np.maximum(need, 0.0)
    if not need.any():
        return need
    k = max(1, int(round(REACH_SMOOTH_FRAMES * fps / 30.0)))
    from scipy.ndimage import maximum_filter1d, uniform_filter1d

    return uniform_filter1d(maximum_filter1d(need, 2 * k + 1, mode="nearest"), 2 * k + 1, mode="nearest")


# ----------------------------------------------------------------------------- goals

def _hermite(length: int, blend: int, value: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """(length, 3) a term starting at ``value (3,)`` with ``velocity (3,)`` per frame and reaching 0
    with zero velocity after ``blend`` frames (0 from there on)."""
    out = np.zeros((length, 3))
    k = min(length, blend)
    u = np.arange(k) / blend
    h00 = (2.0 * u - 3.0) * u * u + 1.0
    h10 = ((u - 2.0) * u + 1.0) * u
    out[:k] = h00[:, None] * value + (h10 * blend)[:, None] * velocity
    return out


def _segments(*modes: np.ndarray) -> list[tuple[int, int]]:
    """[(start, stop)] of the runs over which every array of ``modes (T,)`` is constant."""
    T = modes[0].shape[0]
    change = np.zeros(T, dtype=bool)
    change[0] = True
    for m in modes:
        change[1:] |= m[1:] != m[:-1]
    starts = np.flatnonzero(change)
    return list(zip(starts.tolist(), np.r_[starts[1:], T].tolist()))


def _one_foot(ankle: np.ndarray, toe: np.ndarray, on_ankle: np.ndarray, on_toe: np.ndarray,
              blend: int) -> tuple[np.ndarray, np.ndarray]:
    """The corrections F (T, 3) of the ankle goal and G (T, 3) of the toe goal of one foot whose
    ankle and toe paths are ``ankle``, ``toe (T, 3)`` and contacts ``on_ankle``, ``on_toe (T,)``.

    Segment by segment (runs of constant rules), each correction is its rule plus a Hermite term
    set where the rule changed: a rule is ``(kind, plant, start, value, velocity)``, the term
    starting at ``value`` with ``velocity`` on frame ``start``."""
    T = ankle.shape[0]
    f_mode = np.where(on_ankle, _ANKLE, np.where(on_toe, _TOE, _FREE))
    g_mode = np.where(on_toe, _TOE, _FREE)
    F = np.zeros((T, 3))
    G = np.zeros((T, 3))
    zero = np.zeros(3)
    f_rule = g_rule = (_FREE, zero, 0, zero, zero)
    plant_t = zero
    for a, b in _segments(f_mode, g_mode):
        fm, gm = int(f_mode[a]), int(g_mode[a])
        toe_lands = bool(on_toe[a]) and (a == 0 or not on_toe[a - 1])
        if a == 0:
            prev_f = prev_f_vel = prev_g = prev_g_vel = zero
        else:       # the previous rules carried on to frame a
            prev_f = _f_rule_values(f_rule, a, a + 1, ankle, toe, blend)[0]
            prev_f_vel = prev_f - F[a - 1]
            prev_g = _g_rule_values(g_rule, a, a + 1, toe, prev_f[None], blend)[0]
            prev_g_vel = prev_g - G[a - 1]
        if toe_lands:
            plant_t = toe[a] + prev_g                        # the toe lands where its goal is
        # --- the ankle's correction
        if fm == _ANKLE:
            if a == 0 or not on_ankle[a - 1]:                # lands where its goal is, held exactly
                f_rule = (_ANKLE, ankle[a] + prev_f, a, zero, zero)
        elif a == 0 or fm != f_rule[0] or (fm == _TOE and toe_lands):
            plant = plant_t if fm == _TOE else zero
            base = _f_rule_values((fm, plant, a, zero, zero), a, min(a + 2, T), ankle, toe, blend)
            slope = base[1] - base[0] if base.shape[0] > 1 else zero
            f_rule = (fm, plant, a, prev_f - base[0], prev_f_vel - slope)
        F[a:b] = _f_rule_values(f_rule, a, b, ankle, toe, blend)
        # --- the toe's correction
        if gm == _TOE:
            if toe_lands:
                g_rule = (_TOE, plant_t, a, zero, zero)
        elif a > 0 and on_toe[a - 1]:                        # lifts: follows the foot again
            f_next = F[a + 1] if b - a > 1 else _f_rule_values(f_rule, a + 1, a + 2, ankle, toe, blend)[0] \
                if a + 1 < T else F[a]
            g_rule = (_FREE, zero, a, prev_g - F[a], prev_g_vel - (f_next - F[a]))
        G[a:b] = _g_rule_values(g_rule, a, b, toe, F[a:b], blend)
    return F, G


def _f_rule_values(rule, a: int, b: int, ankle, toe, blend: int) -> np.ndarray:
    """(b - a, 3) an ankle correction rule's values on frames a..b-1."""
    kind, plant, r_start, r_val, r_vel = rule
    if kind == _ANKLE:
        base = plant - ankle[a:b]
    elif kind == _TOE:
        base = plant - toe[a:b]
    else:
        base = np.zeros((b - a, 3))
    return base + _hermite_from(a - r_start, b - a, blend, r_val, r_vel)


def _g_rule_values(rule, a: int, b: int, toe, f_values, blend: int) -> np.ndarray:
    """(b - a, 3) a toe correction rule's values on frames a..b-1 (``f_values`` the foot's F there)."""
    kind, plant, r_start, r_val, r_vel = rule
    base = plant - toe[a:b] if kind == _TOE else f_values
    return base + _hermite_from(a - r_start, b - a, blend, r_val, r_vel)


def _hermite_from(k0: int, length: int, blend: int, value, velocity) -> np.ndarray:
    """(length, 3) the Hermite term of :func:`_hermite` on its frames k0 .. k0 + length - 1."""
    out = np.zeros((length, 3))
    if k0 < blend:
        n = min(length, blend - k0)
        out[:n] = _hermite(k0 + n, blend, value, velocity)[k0:]
    return out


def _held_foot(ankle: np.ndarray, toe: np.ndarray, on_ankle: np.ndarray, on_toe: np.ndarray, blend: int,
               max_offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_one_foot`'s corrections F, G (T, 3) of one foot, its stances ended where a held point
    would be more than ``max_offset`` (horizontally) off the motion's own: from that frame the foot's
    two points are free for ``blend`` + 1 frames (its goals blend back onto its own path), then land
    anew where the contacts say.  Returns F, G and the contacts held, ``on_ankle``, ``on_toe (T,)``.

    Computed chunk by chunk: a foot free for ``blend`` + 1 frames has no correction left, so what
    follows does not depend on what came before."""
    T = ankle.shape[0]
    on_ankle, on_toe = on_ankle.copy(), on_toe.copy()
    F, G = np.zeros((T, 3)), np.zeros((T, 3))
    quiet = blend + 1
    r = 0
    while r < T:
        stands = on_ankle[r:] | on_toe[r:]
        if not stands.any():
            break
        s = r + int(np.argmax(stands))
        free = ~(on_ankle[s:] | on_toe[s:])
        run = np.convolve(free, np.ones(quiet, dtype=int), mode="full")[:free.size]      # free frames ending here
        ends = np.flatnonzero(run >= quiet)
        e = s + int(ends[0]) + 1 if ends.size else T
        f, g = _one_foot(ankle[s:e], toe[s:e], on_ankle[s:e], on_toe[s:e], blend)
        off = np.maximum(np.hypot(f[:, 0], f[:, 2]), np.hypot(g[:, 0], g[:, 2]))
        over = np.flatnonzero((on_ankle[s:e] | on_toe[s:e]) & (off > max_offset))
        if over.size:                  # end the stance there and do this chunk again
            t = s + int(over[0])
            on_ankle[t:t + quiet] = False
            on_toe[t:t + quiet] = False
            continue
        F[s:e], G[s:e] = f, g
        r = e
    return F, G, on_ankle, on_toe


def foot_goals(soles, contacts, *, blend_frames: int = BLEND_FRAMES,
               max_offset: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The IK goals of the ankles and toes ``((T, 2, 3), (T, 2, 3))`` that hold each standing sole
    point of ``soles (T, 4, 3)`` (``contacts (T, 4)``) where it landed (see the module docstring),
    never below the points' floor levels, and the contacts held ``(T, 4)``: a stance is ended where
    its hold would be more than ``max_offset`` (:data:`MAX_HOLD_OFFSET`) off the motion's own path."""
    soles = np.asarray(soles, dtype=float)
    held = np.array(contacts, dtype=bool)
    max_offset = MAX_HOLD_OFFSET if max_offset is None else max_offset
    ankle_goals = np.empty((soles.shape[0], 2, 3))
    toe_goals = np.empty((soles.shape[0], 2, 3))
    for side in range(2):
        a, t = 2 * side, 2 * side + 1
        F, G, held[:, a], held[:, t] = _held_foot(soles[:, a], soles[:, t], held[:, a], held[:, t], blend_frames,
                                                  max_offset)
        ankle_goals[:, side] = soles[:, a] + F
        toe_goals[:, side] = soles[:, t] + G
        ankle_goals[:, side, 1] = np.maximum(ankle_goals[:, side, 1], foot_contact.SOLE_FLOOR_LEVELS[a])
        toe_goals[:, side, 1] = np.maximum(toe_goals[:, side, 1], foot_contact.SOLE_FLOOR_LEVELS[t])
    return ankle_goals, toe_goals, held


# ----------------------------------------------------------------------------- the legs

def solve_legs(pose, ankle_goals, toe_goals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses ``(T, 79)`` whose legs reach ``ankle_goals`` and ``toe_goals (T, 2, 3)`` by the standard
    skeleton's leg and toe IK (:data:`.skeleton.STANDARD_IK_CHAINS`, MMD's loop counts and limits,
    each frame starting from the pose's own 足, ひざ and 足首), and where the solved ankles and toes
    are ``(T, 2, 3)`` each.  Everything but 足, ひざ and 足首 is the input's."""
    pose = np.array(pose, dtype=float)
    rot, trans = STANDARD.pose_to_local(pose)
    pos, wrot = STANDARD.forward_kinematics(rot, trans)
    chains = {c.ik_bone: c for c in STANDARD.ik_chains}
    heads = STANDARD.rest_heads
    ankles = np.empty((pose.shape[0], 2, 3))
    toes = np.empty((pose.shape[0], 2, 3))
    for side, (leg_ik, toe_ik, thigh, knee, ankle, toe) in enumerate(FEET):
        j = [STANDARD.index(n) for n in (thigh, knee, ankle, toe)]
        parent = STANDARD.parents[j[0]]
        leg = chains[leg_ik]
        solved = ik.solve_ccd(pos[:, j[0]], wrot[:, parent], rot[:, j[:2]],
                              np.array([heads[j[1]] - heads[j[0]], heads[j[2]] - heads[j[1]]]),
                              ankle_goals[:, side], iterations=leg.iterations,
                              unit_angle=leg.max_angle_per_step_rad,
                              hinge=tuple(n in leg.knee_links for n in (thigh, knee)))
        knee_world = quat.multiply(quat.multiply(wrot[:, parent], solved.rotations[:, 0]), solved.rotations[:, 1])
        foot = chains[toe_ik]
        toe_solved = ik.solve_ccd(solved.effector, knee_world, rot[:, j[2]:j[2] + 1],
                                  (heads[j[3]] - heads[j[2]])[None], toe_goals[:, side],
                                  iterations=foot.iterations, unit_angle=foot.max_angle_per_step_rad)
        for name, q in ((thigh, solved.rotations[:, 0]), (knee, solved.rotations[:, 1]),
                        (ankle, toe_solved.rotations[:, 0])):
            cols = pose_rotation_slice(POSE_ROTATION_BONES.index(name))
            pose[:, cols] = quat.make_continuous(quat.align_to(q, pose[:, cols]), axis=0)
        ankles[:, side] = solved.effector
        toes[:, side] = toe_solved.effector
    return pose, ankles, toes
