# SPDX-License-Identifier: GPL-3.0-or-later
"""Directing a generated dance bar by bar: redo, choose, lock, copy and mirror bars.

The entry points the CLI (``generate --plan``) and the Blender panel's Direct part call:

- :func:`plan_of_dance`: the :class:`.model.dance_plan.DancePlan` of a dance ``generate`` made;
- :func:`dance_of_plan`: the dance a plan gives again (the same poses, the same VMD bytes);
- the operations on a plan, each giving a new plan: :func:`redo`, :func:`set_vocabulary`,
  :func:`set_lock`, :func:`copy_bars`, :func:`mirror_bars`; :func:`candidates` ranks one bar's moves,
  :func:`move_picture` draws one (a thumbnail);
- :func:`splice`: the previous dance's VMD with the bars the new plan changed danced anew.

What an operation touches.  For the changed bars ``a .. b`` (grid bar numbers), the region runs from
the start of bar a − 1 to the end of bar b + 1.  Only the windows of a .. b change; the region is
rendered again from the plan (``bar_rendering.render_span``, with :data:`PLANT_MARGIN_BARS` bars
either side so the feet are planted with their context, ``foot_planting.plant_feet``) and faded from
the previous VMD's own playback (so a user's edits there stay) into the new motion over
:data:`LEFT_FADE` and out over :data:`RIGHT_FADE`; :mod:`.motion.key_splice` keys the region, every
key outside it the same key.  Bars are numbered as the beat markers name them: Bar 1 is the first
bar start at or after the song's time 0 (``BeatGrid.first_bar_from``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .errors import UserInputError
from .runs import true_runs
from .model.bar_rendering import BarRendering, render_span
from .model.dance_plan import DancePlan, model_digest
from .motion import pose_picture
from .motion.vmd_layout import VMD_FPS

__all__ = ["LEFT_FADE", "RIGHT_FADE", "PLANT_MARGIN_BARS", "SongMusic", "settings_of", "plan_of_dance",
           "dance_of_plan", "parse_range", "redo", "set_vocabulary", "candidates", "set_lock", "copy_bars",
           "mirror_bars", "PICTURE_TIMES", "move_picture", "changed_runs", "bar_runs_text", "locked_runs", "song_frames", "region_frames", "splice"]

#: The fade from the old motion into the new, in bar positions relative to the first changed bar a:
#: old up to a − 0.8, new from a − 0.5 (where bar a's window starts fading in).
LEFT_FADE = (-0.8, -0.5)
#: ... and back, relative to the last changed bar b: new up to b + 1 (bar b's window ends), old from b + 1.5.
RIGHT_FADE = (1.0, 1.5)
#: Bars rendered and planted beyond the region on either side (the feet's context).
PLANT_MARGIN_BARS = 1


# ----------------------------------------------------------------------------- the plan of a dance

def settings_of(*, seed: int, variation: float, beat_accent: float, tolerance=None, ik_legs: bool = True,
                every_frame: bool = False, direction=None) -> dict:
    """The plan's settings (``dance_plan``) of a dance generated with these options."""
    from .model.song_plan import Direction
    from .motion.keyreduce import Tolerance

    tolerance = tolerance or Tolerance()
    direction = direction or Direction()
    extra = {} if tolerance.blender_deg is None else {"blender_deg": float(tolerance.blender_deg)}
    return extra | {"fps": float(VMD_FPS), "seed": int(seed), "variation": float(variation),
            "beat_accent": float(beat_accent), "rotation_tolerance": float(tolerance.rotation_deg),
            "position_tolerance": float(tolerance.position), "ik_legs": bool(ik_legs),
            "every_frame": bool(every_frame), "follow_repeats": bool(direction.follow_repeats),
            "repeat_mode": str(direction.repeat_mode), "follow_energy": bool(direction.follow_energy)}


def plan_of_dance(dance, model, audio_sha256: str, settings: dict) -> DancePlan:
    """The plan of ``dance`` (a ``GeneratedDance`` with its ``rendering``) of the song whose audio has
    ``audio_sha256``, made by ``model`` with ``settings`` (:func:`settings_of`)."""
    from pathlib import Path

    grid = dance.grid
    first_bar = grid.first_bar_from(0.0)
    n = dance.bars.size
    sections, repeat_of = [], None
    structure = dance.plan.structure if dance.plan is not None else None
    if structure is not None:
        sections = [list(s) for s in structure.section_ranges(first_bar)]
        src = np.asarray(dance.plan.copy_of, dtype=np.int64)
        repeat_of = np.where(src >= 0, dance.bars[np.maximum(src, 0)] - first_bar + 1, 0)
    name = Path(model.path).name if getattr(model, "path", None) is not None else "(in memory)"
    return DancePlan(song={"audio_sha256": audio_sha256, "duration": float(dance.duration),
                           "beat_times": [float(t) for t in grid.times],
                           "beat_positions": [float(p) for p in grid.positions]},
                     model={"sha256": model_digest(model), "name": name}, settings=dict(settings),
                     bars=np.asarray(dance.bars, dtype=np.int64).copy(), first_bar=int(first_bar),
                     rendering=dance.rendering, locked=np.zeros(n, dtype=bool), sections=sections,
                     repeat_of=repeat_of, history={})


def direction_of_settings(settings: dict):
    from .model.song_plan import Direction

    return Direction(follow_repeats=settings["follow_repeats"], repeat_mode=settings["repeat_mode"],
                     follow_energy=settings["follow_energy"])


def tolerance_of_settings(settings: dict):
    """The key tolerance of a plan's settings (with ``blender_deg``, the Blender side's, when recorded)."""
    from .motion.keyreduce import Tolerance

    return Tolerance(rotation_deg=settings["rotation_tolerance"], position=settings["position_tolerance"],
                     blender_deg=settings.get("blender_deg"))


def dance_of_plan(audio_path, plan: DancePlan, model):
    """The planted dance ``plan`` gives for the song at ``audio_path`` (``pipeline.generate_dance`` of
    the plan's bars, beats and settings): the same dance as the one the plan was written from."""
    from .pipeline import generate_dance

    s = plan.settings
    return generate_dance(audio_path, beats=plan.grid(), model=model, fps=VMD_FPS, seed=s["seed"],
                          variation=s["variation"], beat_accent=s["beat_accent"],
                          direction=direction_of_settings(s), rendering=plan.rendering)


# ----------------------------------------------------------------------------- the song's music

@dataclass
class SongMusic:
    """What redo and the candidates need of a song: its model, beat grid, bars and the log music
    emission of every bar ``(N, K)`` (``Model.music_emissions``, with the plan's direction)."""

    model: object
    grid: object
    duration: float
    bars: np.ndarray
    emission: np.ndarray

    @classmethod
    def of_samples(cls, y, sr, plan: DancePlan, model) -> "SongMusic":
        from .model.song_plan import plan_song
        from .model.windows import feature_windows, window_times
        from .music import audio, bar_features
        from .music.song_structure import analyse_song

        grid = plan.grid()
        duration = len(y) / sr
        mel, chroma = audio.mel_and_chroma(y, sr)
        features = audio.compute_features(y, sr, mel_power=mel)
        bars = plan.bars
        music = feature_windows(features, grid, bars)
        times = window_times(grid, bars)
        inside = (times >= 0.0) & (times <= duration)
        song_plan = plan_song(analyse_song(bar_features.bar_music(mel, chroma, grid, bars)),
                              direction_of_settings(plan.settings), bars.size)
        return cls(model=model, grid=grid, duration=duration, bars=bars,
                   emission=model.music_emissions(music, inside, song_plan))

    @classmethod
    def of_file(cls, audio_path, plan: DancePlan, model) -> "SongMusic":
        from .music import audio

        y, sr = audio.load_audio(audio_path)
        return cls.of_samples(y, sr, plan, model)


# ----------------------------------------------------------------------------- operations on a plan

def parse_range(text: str, plan: DancePlan) -> tuple[int, int]:
    """(lo, hi) bar indices of ``"9-16"``, ``"12"`` or ``"all"`` (bar numbers as the markers name them)."""
    text = str(text).strip()
    if text == "all":
        return 0, plan.num_bars - 1
    try:
        if "-" in text[1:]:
            cut = text.index("-", 1)
            first, last = int(text[:cut]), int(text[cut + 1:])
        else:
            first = last = int(text)
    except ValueError:
        raise UserInputError(f"bars {text!r}: give a bar or a range of bars, e.g. 9-16 (or all)") from None
    if last < first:
        raise UserInputError(f"bars {text}: the last bar comes before the first; e.g. 9-16")
    return plan.index_of(first), plan.index_of(last)


def _label(plan: DancePlan, lo: int, hi: int) -> str:
    numbers = plan.numbers()
    return f"{numbers[lo]}-{numbers[hi]}"


def _check_unlocked(plan: DancePlan, lo: int, hi: int, what: str) -> None:
    locked = np.flatnonzero(plan.locked[lo:hi + 1]) + lo
    if locked.size:
        n = int(plan.numbers()[locked[0]])
        raise UserInputError(f"bar {n} is locked, so it cannot be {what}; unlock it first (--unlock {n})")


def redo(plan: DancePlan, music: SongMusic, lo: int, hi: int, *, seed: int | None = None) -> DancePlan:
    """New moves for bars ``lo .. hi`` (``bar_choice.redo_path``; locked bars kept): the best sequence
    given the fixed bars around them that differs from every one the range had (the plan's history),
    so redoing again steps through the alternatives.  ``seed`` seeds the new bars' posterior draws
    (with variation > 0); default: a new seed for each try."""
    from .model.bar_choice import redo_path

    key = _label(plan, lo, hi)
    history = {k: [list(s) for s in v] for k, v in plan.history.items()}
    tried = history.setdefault(key, [plan.rendering.vocab[lo:hi + 1].tolist()])
    path = redo_path(music.model, music.emission, plan.rendering.vocab, lo, hi, locked=plan.locked,
                     excluded=tried)
    changed = np.flatnonzero(path != plan.rendering.vocab)
    if seed is None:
        seed = int(plan.settings["seed"]) + len(tried)
    free = np.arange(lo, hi + 1)[~plan.locked[lo:hi + 1]]
    rendering = plan.rendering.with_bars(free, vocab=path[free], seed=int(seed), draw=free, mirror=False, vary=False)
    tried.append(path[lo:hi + 1].tolist())
    if changed.size == 0 and free.size and plan.settings["variation"] == 0:
        history[key] = tried[-1:]
    return plan.with_rendering(rendering, history=history)


def set_vocabulary(plan: DancePlan, index: int, vocab: int, model) -> DancePlan:
    """Bar ``index`` danced with vocabulary ``vocab`` (one generation may use)."""
    _check_unlocked(plan, index, index, "changed")
    allowed = model.generated_vocabularies
    if not (0 <= vocab < allowed.size and allowed[vocab]):
        raise UserInputError(f"vocabulary {vocab} is not one the model dances (see --candidates BAR)")
    rendering = plan.rendering.with_bars([index], vocab=int(vocab), draw=index, mirror=False, vary=False)
    return plan.with_rendering(rendering)


def candidates(plan: DancePlan, music: SongMusic, index: int):
    """The vocabularies for bar ``index`` ranked by the model's fit (``bar_choice.ranked_candidates``)."""
    from .model.bar_choice import ranked_candidates

    return ranked_candidates(music.model, music.emission, plan.rendering.vocab, index)


#: Where a move's thumbnail shows its vocabulary, as fractions of its window: two faint poses, then the
#: solid one at the window's middle.
PICTURE_TIMES = (0.2, 0.8, 0.5)


def move_picture(model, vocab: int, size: int = pose_picture.SIZE) -> np.ndarray:
    """(size, size, 4) RGBA thumbnail of vocabulary ``vocab``'s move: stick figures of its posterior
    mean at :data:`PICTURE_TIMES` of its window (``pose_picture.stick_figure``, row 0 at the top)."""
    t = np.asarray(model.grid_t, dtype=float)
    times = t[0] + np.asarray(PICTURE_TIMES) * (t[-1] - t[0])
    return pose_picture.stick_figure(model.window_poses(int(vocab), times), size)


def set_lock(plan: DancePlan, lo: int, hi: int, locked: bool) -> DancePlan:
    """Bars ``lo .. hi`` locked (kept by every later redo and regenerate) or unlocked."""
    flags = plan.locked.copy()
    flags[lo:hi + 1] = bool(locked)
    return replace(plan, locked=flags)


def copy_bars(plan: DancePlan, lo: int, hi: int, dest: int) -> DancePlan:
    """Bars ``lo .. hi`` danced again from bar index ``dest`` on: the same vocabulary, draw and mirror."""
    count = hi - lo + 1
    if dest + count > plan.num_bars:
        last = int(plan.numbers()[-1])
        raise UserInputError(f"a copy of {count} bars from bar {int(plan.numbers()[dest])} runs past the song's "
                             f"last bar {last}")
    if dest <= hi and dest + count - 1 >= lo:
        raise UserInputError("the copy would overlap the bars it copies; copy to a bar after or before them")
    _check_unlocked(plan, dest, dest + count - 1, "copied onto")
    r = plan.rendering
    src = np.arange(lo, hi + 1)
    rendering = r.with_bars(np.arange(dest, dest + count), vocab=r.vocab[src], seed=r.seed[src], draw=r.draw[src],
                            mirror=r.mirror[src], vary=r.vary[src])
    return plan.with_rendering(rendering)


def mirror_bars(plan: DancePlan, lo: int, hi: int) -> DancePlan:
    """Bars ``lo .. hi`` mirrored left ↔ right (mirroring twice gives them back)."""
    _check_unlocked(plan, lo, hi, "mirrored")
    index = np.arange(lo, hi + 1)
    rendering = plan.rendering.with_bars(index, mirror=~plan.rendering.mirror[index])
    return plan.with_rendering(rendering)


def changed_runs(old: BarRendering, new: BarRendering) -> list[tuple[int, int]]:
    """(first, last) bar indices of the runs of bars whose rendering differs, runs whose regions
    (one bar beyond each end, plus the fades) would touch merged into one."""
    diff = np.zeros(len(old), dtype=bool)
    for name in ("vocab", "seed", "draw", "mirror", "vary"):
        diff |= getattr(old, name) != getattr(new, name)
    idx = np.flatnonzero(diff)
    runs: list[list[int]] = []
    for i in idx.tolist():
        if runs and i - runs[-1][1] <= 3:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return [(a, b) for a, b in runs]



def bar_runs_text(runs) -> str:
    """``1–8, 20``: runs of bars given as (first, last) bar numbers (as the markers name them), or ""."""
    return ", ".join(f"{a}–{b}" if b > a else f"{a}" for a, b in runs)


def locked_runs(plan: DancePlan) -> list[tuple[int, int]]:
    """(first, last) bar numbers of each run of consecutive locked bars."""
    numbers = plan.numbers()
    return [(int(numbers[a]), int(numbers[b - 1])) for a, b in zip(*true_runs(plan.locked))]


# ----------------------------------------------------------------------------- splicing the VMD

def _smooth_step(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def song_frames(plan: DancePlan) -> int:
    """The number of VMD frames of the plan's song (frames 0 .. floor(duration · 30))."""
    return int(math.floor(float(plan.song["duration"]) * VMD_FPS + 1e-9)) + 1


def region_frames(grid, a: int, b: int, n_frames: int, fps: float = VMD_FPS) -> tuple[int, int]:
    """(first, last) frames of the region of grid bars a .. b: the start of bar a − 1 to the end of bar b + 1."""
    first = max(0, int(math.ceil(float(grid.position_to_time(a - 1.0)) * fps - 1e-6)))
    last = min(n_frames - 1, int(math.floor(float(grid.position_to_time(b + 2.0)) * fps + 1e-6)))
    return first, last


def _region(grid, a: int, b: int, n_frames: int, fps: float):
    """Frames (first, still_left, still_right, last) of the region of grid bars a .. b, and the
    weight of the new motion ``w (last − first + 1,)``."""
    first, last = region_frames(grid, a, b, n_frames, fps)
    frames = np.arange(first, last + 1)
    p = np.asarray(grid.time_to_position(frames / fps), dtype=float)
    w = _smooth_step((p - (a + LEFT_FADE[0])) / (LEFT_FADE[1] - LEFT_FADE[0]))
    w = np.minimum(w, 1.0 - _smooth_step((p - (b + RIGHT_FADE[0])) / (RIGHT_FADE[1] - RIGHT_FADE[0])))
    w[p < a + LEFT_FADE[0]] = 0.0
    w[p > b + RIGHT_FADE[1]] = 0.0
    zero_left = np.flatnonzero((w == 0.0) & (p < a))
    zero_right = np.flatnonzero((w == 0.0) & (p > b))
    still_left = first + int(zero_left[-1]) if zero_left.size else first - 1
    still_right = first + int(zero_right[0]) if zero_right.size else last + 1
    return first, still_left, still_right, last, w


def _new_tracks(model, plan: DancePlan, first: int, last: int, n_frames: int):
    """The new motion of frames ``first .. last`` as the VMD keys it: (FK poses (T, 79), IK bone
    locations {name: (T, 3)} or None, contacts (T, 4))."""
    from .motion.dance_keys import ik_bone_locations
    from .motion.foot_planting import LEG_BONES, plant_feet
    from .motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

    s = plan.settings
    grid = plan.grid()
    margin = int(math.ceil(PLANT_MARGIN_BARS * 4 * 60.0 / grid.tempo_bpm() * VMD_FPS))
    s0, s1 = max(0, first - margin), min(n_frames - 1, last + margin)
    pose = render_span(model, plan.rendering, plan.bars, grid, s0, s1, fps=VMD_FPS, accent=s["beat_accent"],
                       variation=s["variation"]).astype(np.float32)
    feet = plant_feet(pose, VMD_FPS)
    planted = feet.pose.astype(np.float32).astype(float)
    cut = slice(first - s0, last - s0 + 1)
    if not s["ik_legs"]:
        return planted[cut], None, feet.contacts[cut]
    keyed = planted.copy()
    if s.get("leg_fk") != "planted":               # (Blender's actions key the planted legs' rotations)
        for name in LEG_BONES:
            cols = pose_rotation_slice(POSE_ROTATION_BONES.index(name))
            keyed[:, cols] = feet.ik_start[:, cols]
    legs = {name: loc[cut] for name, loc in ik_bone_locations(planted).items()}
    return keyed[cut], legs, feet.contacts[cut]


def _track_values(track) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if track is None:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 7)), np.zeros((0, 4, 4), dtype=np.uint8)
    return (np.asarray(track.frames, dtype=np.int64), np.c_[track.locations, track.rotations],
            np.asarray(track.interpolation, dtype=np.uint8))


def _align(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.where(np.sum(q * ref, axis=-1, keepdims=True) < 0.0, -q, q)


def splice(old_vmd, old_plan: DancePlan, new_plan: DancePlan, model):
    """The VMD of ``new_plan`` (see :func:`_splice`), with BLAS on one thread (small matrices)."""
    from .model.generation import single_threaded_blas

    with single_threaded_blas():
        return _splice(old_vmd, old_plan, new_plan, model)


def _splice(old_vmd, old_plan: DancePlan, new_plan: DancePlan, model):
    """The VMD of ``new_plan``: ``old_vmd`` (the dance of ``old_plan``, with whatever the user edited)
    with the regions of the bars whose rendering changed keyed anew (module doc); every other record
    of the file as it was."""
    from .motion.vmd import VmdMotion

    runs = changed_runs(old_plan.rendering, new_plan.rendering)
    motion = old_vmd
    for lo, hi in runs:
        motion = _splice_region(motion, new_plan, model, int(new_plan.bars[lo]), int(new_plan.bars[hi]))
    if motion is old_vmd:
        motion = replace(old_vmd, bones=np.array(old_vmd.bones), path=None)
    assert isinstance(motion, VmdMotion)
    return motion


def _splice_region(motion, plan: DancePlan, model, a: int, b: int):
    from .motion import quat
    from .motion.curves import sample_tracks
    from .motion.dance_keys import IK_POSITION_TOLERANCE
    from .motion.key_splice import LINEAR_CURVES, Region, Span, key_span, reduce_spans, splice_keys
    from .motion.keyreduce import Tolerance, preferred_frames
    from .motion.skeleton import POSE_POSITION_BONE, POSE_ROTATION_BONES, pose_rotation_slice
    from .motion.vmd import BoneTrack, VmdMotion

    s = plan.settings
    grid = plan.grid()
    n_frames = song_frames(plan)
    first, still_left, still_right, last, w = _region(grid, a, b, n_frames, VMD_FPS)
    p = np.asarray(grid.time_to_position(np.arange(first, last + 1) / VMD_FPS), dtype=float)
    region = Region(first, still_left, still_right, last, open_left=a == int(plan.bars[0]),
                    open_right=b == int(plan.bars[-1]))
    if region.open_left:
        w[p < a] = 1.0
    if region.open_right:
        w[p > b] = 1.0
    keyed, legs, contacts = _new_tracks(model, plan, first, last, n_frames)
    names = [POSE_POSITION_BONE] + list(POSE_ROTATION_BONES) + (list(legs) if legs is not None else [])
    old_tracks = motion.bone_tracks(set(names))
    old_loc, old_rot = sample_tracks([old_tracks.get(n) for n in names], np.arange(first, last + 1))
    held = np.c_[contacts[:, 0] | contacts[:, 1], contacts[:, 2] | contacts[:, 3]] & (w == 1.0)[:, None]
    wc = w[:, None]
    targets, spans, old_keys = [], [], []
    for j, name in enumerate(names):
        loc, rot = old_loc[:, j].copy(), old_rot[:, j].copy()
        is_leg = legs is not None and name in legs
        if name == POSE_POSITION_BONE:
            loc = (1.0 - wc) * loc + wc * keyed[:, :3]
        elif is_leg:
            loc = (1.0 - wc) * loc + wc * legs[name]
        else:
            q = _align(keyed[:, pose_rotation_slice(POSE_ROTATION_BONES.index(name))], rot)
            rot = quat.normalize((1.0 - wc) * rot + wc * q)
        targets.append(np.c_[loc, rot])
        of, ov, oc = _track_values(old_tracks.get(name))
        old_keys.append((of, ov, oc))
        ka, kb, _, _ = key_span(of, region)
        part = slice(ka - first, kb - first + 1)
        if name == POSE_POSITION_BONE:
            spans.append(Span(ka, locations=loc[part]))
        elif is_leg:
            side = 0 if name.startswith("左") else 1
            spans.append(Span(ka, locations=loc[part], held=held[part, side]))
        else:
            spans.append(Span(ka, rotations=rot[part]))
    if s["every_frame"]:
        reduced = []
        for j, sp in enumerate(spans):
            f = np.arange(sp.start, sp.start + (sp.locations if sp.rotations is None else sp.rotations).shape[0])
            values = targets[j][f - first][:, :3] if sp.rotations is None else targets[j][f - first][:, 3:]
            reduced.append((f, values, np.broadcast_to(LINEAR_CURVES, (f.size, 4, 4))))
    else:
        preferred = preferred_frames(grid, n_frames, VMD_FPS)
        fk = [j for j, sp in enumerate(spans) if sp.held is None]
        ik = [j for j, sp in enumerate(spans) if sp.held is not None]
        reduced = [None] * len(spans)
        for group, tolerance, pref in ((fk, tolerance_of_settings(s), preferred),
                                       (ik, Tolerance(position=IK_POSITION_TOLERANCE), None)):
            if group:
                for j, r in zip(group, reduce_spans([spans[j] for j in group], fps=VMD_FPS, tolerance=tolerance,
                                                    preferred=pref)):
                    reduced[j] = r
    new_tracks, drops = [], {}
    for j, name in enumerate(names):
        f, v, c = reduced[j]
        full = np.tile(np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (len(f), 1))
        if spans[j].rotations is not None:
            full[:, 3:] = v
        else:
            full[:, :3] = v
        of, ov, oc = old_keys[j]
        spliced = splice_keys(of, ov, oc, targets[j][0], targets[j][-1], region, (f, full, c))
        old = old_tracks.get(name)
        new_tracks.append(BoneTrack(name, spliced.frames, spliced.values[:, :3], spliced.values[:, 3:],
                                    spliced.curves.copy(), None if old is None else old.raw_name))
        drops[name] = (spliced.drop_from, spliced.drop_to)
    names_of_records = np.asarray(motion.bone_names(), dtype=object)
    frames_of_records = np.asarray(motion.bones["frame"], dtype=np.int64)
    keep = np.ones(motion.bones.shape[0], dtype=bool)
    for name, (lo_drop, hi_drop) in drops.items():
        keep &= ~((names_of_records == name) & (frames_of_records >= lo_drop) & (frames_of_records <= hi_drop))
    added = VmdMotion.from_bone_tracks(new_tracks).bones
    return replace(motion, bones=np.concatenate([np.asarray(motion.bones)[keep], added]), path=None)
