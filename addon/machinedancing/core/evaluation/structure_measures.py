# SPDX-License-Identifier: GPL-3.0-or-later
"""Does a dance follow its song's structure? The measures of issue 20, as the issue defines them.

Bars come from the song's beats: the bars n whose span [n, n + 1) lies wholly inside both the
song and the dance (:func:`whole_bars`).

* **Music distance** of two bars and of two 4-bar blocks: ``bar_features.music_distance`` and
  ``bar_features.block_distance`` (per-beat chroma cosine + MFCC 1–13 Euclidean, each over its
  median over all bar pairs; blocks: the mean over their aligned bars).
* **Dance distance** of two bars (:func:`bar_distances`): the dance's body joints as MMD plays
  them (:class:`DanceJoints`: FK of the 79-d pose at 30 fps; a VMD baked with its leg IK solved,
  as ``motion.bake`` does) at :data:`SAMPLES_PER_BAR` times per bar (bar positions n + k / 32 on
  the song's beats, linear between frames), each bar moved so its mean horizontal センター
  position is at x = z = 0, then the mean over samples and joints of the Euclidean distance (MMD
  units).  Of two blocks: the mean over their aligned bars.
* **Repeat pairs** (:func:`repeat_measure`): of the block pairs at lags ≥ :data:`MIN_LAG_BARS`
  bars, the :data:`REPEAT_SHARE` most similar in music; **non-repeat pairs**: the least similar
  half.  **AUC**: the chance that a repeat pair's dance blocks are closer than a non-repeat
  pair's (ties count half; 0.5 = no link, 1 = every repeat danced more alike than any
  non-repeat).  **Strongest repeat**: the dance distance of the single most similar music block
  pair, as the percentage of all pairs' dance distances below it (0 % = danced most alike).
* **Loudness and speed** (:func:`loudness_speed`): Spearman's correlation over bars of the
  bar's loudness (``BarMusic.loudness``) and the dance's upper-body speed relative to センター
  in that bar (:func:`bar_speeds`, the 30-fps frame steps that start in the bar; the whole-song
  speed of ``song_checks`` is this speed over the whole dance).
* **Twins** across two dances (:func:`twin_share`): the share of one dance's bars that have a
  bar in the other within :data:`TWIN_DISTANCE` (the dance distance above); **shared pairs**
  (:func:`shared_pair_share`): the share of one dance's consecutive bar pairs (labels n, n + 1:
  vocabularies, or a baseline's pasted windows) that also occur in the other.
* **The path's advantages** (:func:`path_advantages`): per bar along a decoded vocabulary path,
  the chosen vocabulary's log emission minus the mean over the other allowed vocabularies, and
  the same for the log transition from the previous bar's vocabulary (nats; mean over bars).

The replaced-music probe: :mod:`.music_replacement`.  Shapes: T frames, J body joints (22),
N bars, S = 32 samples per bar.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import metrics
from ..model.energy import ROOT_JOINT, UPPER_BODY_JOINTS
from ..motion.skeleton import STANDARD
from ..music.bar_features import BarMusic, block_distance, music_distance

__all__ = ["SAMPLES_PER_BAR", "BLOCK_BARS", "MIN_LAG_BARS", "REPEAT_SHARE", "NON_REPEAT_SHARE", "TWIN_DISTANCE",
           "DanceJoints", "whole_bars", "bar_sample_times", "bar_windows", "bar_distances", "bar_speeds",
           "block_pairs", "auc", "RepeatMeasure", "repeat_measure", "spearman", "loudness_speed",
           "twin_share", "consecutive_pairs", "shared_pair_share", "path_advantages", "SongDance", "song_dance",
           "bar_music_of", "bar_music_subset", "structure_row"]

SAMPLES_PER_BAR = 32
BLOCK_BARS = 4
MIN_LAG_BARS = 4
#: Repeat pairs: this share of the block pairs, the most similar in music ...
REPEAT_SHARE = 0.05
#: ... non-repeat pairs: this share, the least similar.
NON_REPEAT_SHARE = 0.5
#: Two bars nearer than this (MMD units, the dance distance) are twins: the copy distance.
TWIN_DISTANCE = metrics.COPY_DISTANCE

_BODY = metrics.body_joint_indices(STANDARD)
_BODY_NAMES = tuple(STANDARD.names[i] for i in _BODY)
_ROOT = _BODY_NAMES.index(ROOT_JOINT)
_UPPER = np.array([_BODY_NAMES.index(n) for n in UPPER_BODY_JOINTS])


@dataclass(frozen=True)
class DanceJoints:
    """A dance as MMD plays it: body joints ``joints (T, J, 3)`` (MMD units) at ``times (T,)`` s
    (increasing; 30 fps for a VMD), on the song's time axis."""

    times: np.ndarray
    joints: np.ndarray

    @classmethod
    def from_pose(cls, pose, times) -> "DanceJoints":
        """FK body joints of poses ``(T, 79)`` at ``times (T,)``."""
        return cls(np.asarray(times, dtype=float), metrics.pose_body_joints(np.asarray(pose, dtype=float)))

    @classmethod
    def of_generated(cls, dance) -> "DanceJoints":
        """A ``GeneratedDance``'s FK joints (its poses are the FK keys its VMD plays)."""
        return cls.from_pose(dance.pose, dance.times)

    def at(self, t) -> np.ndarray:
        """``(K, J, 3)`` joints at times ``t (K,)``, linear between frames (held beyond the ends)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        x = np.interp(t, self.times, np.arange(self.times.size, dtype=float))
        i = np.minimum(np.floor(x).astype(int), max(self.times.size - 2, 0))
        j = np.minimum(i + 1, self.times.size - 1)
        w = (x - i)[:, None, None]
        return (1.0 - w) * self.joints[i] + w * self.joints[j]


def whole_bars(grid, start: float, end: float) -> np.ndarray:
    """(N,) the bars n of ``grid`` whose span [n, n + 1) lies inside [start, end] (seconds)."""
    lo = int(np.ceil(float(grid.time_to_position(start)) - 1e-9))
    hi = int(np.floor(float(grid.time_to_position(end)) + 1e-9)) - 1
    return np.arange(lo, hi + 1) if hi >= lo else np.zeros(0, dtype=np.int64)


def bar_sample_times(grid, bars) -> np.ndarray:
    """(N, S) the times of bar positions n + k / S, k = 0 .. S − 1, of each bar n."""
    pos = np.asarray(bars, dtype=float)[:, None] + np.arange(SAMPLES_PER_BAR)[None, :] / SAMPLES_PER_BAR
    return np.asarray(grid.position_to_time(pos), dtype=float)


def bar_windows(dance: DanceJoints, grid, bars) -> np.ndarray:
    """(N, S, J, 3) the dance's joints at each bar's samples, each bar centred horizontally
    (its mean センター x, z at 0)."""
    t = bar_sample_times(grid, bars)
    if t.size == 0:
        return np.zeros((0, SAMPLES_PER_BAR, _BODY.size, 3))
    w = dance.at(t.reshape(-1)).reshape(t.shape + (-1, 3))
    return metrics.center_windows(w, _ROOT)


def bar_distances(a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """(Na, Nb) dance distance of every bar of centred bar windows ``a (Na, S, J, 3)`` to every bar of
    ``b`` (default ``a``): mean over samples and joints of the Euclidean distance."""
    return metrics.window_distances(a, a if b is None else b, centred=True)


def bar_speeds(dance: DanceJoints, grid, bars) -> np.ndarray:
    """(N,) upper-body speed relative to センター (units / s) in each bar: the mean over the frame
    steps that start in the bar (``energy.upper_body_speed``'s definition)."""
    rel = dance.joints[:, _UPPER] - dance.joints[:, _ROOT:_ROOT + 1]
    step = np.linalg.norm(np.diff(rel, axis=0), axis=2).mean(axis=1) / np.diff(dance.times)   # (T - 1,)
    pos = np.asarray(grid.time_to_position(dance.times[:-1]), dtype=float)
    cell = np.floor(pos).astype(np.int64)
    bars = np.asarray(bars, dtype=np.int64)
    out = np.full(bars.size, np.nan)
    if bars.size == 0:
        return out
    ok = (cell >= bars[0]) & (cell <= bars[-1])
    sums = np.bincount(cell[ok] - bars[0], weights=step[ok], minlength=bars[-1] - bars[0] + 1)
    counts = np.bincount(cell[ok] - bars[0], minlength=bars[-1] - bars[0] + 1)
    idx = bars - bars[0]
    return np.where(counts[idx] > 0, sums[idx] / np.maximum(counts[idx], 1), np.nan)


def block_pairs(n_blocks: int, min_lag: int = MIN_LAG_BARS) -> tuple[np.ndarray, np.ndarray]:
    """The block pairs (i, j), j − i ≥ ``min_lag``: two (P,) index arrays."""
    return np.triu_indices(max(int(n_blocks), 0), int(min_lag))


def auc(closer, farther) -> float:
    """P(x < y) + ½ P(x = y) for x from ``closer (P,)`` and y from ``farther (Q,)`` (Mann–Whitney)."""
    from scipy.stats import rankdata

    x = np.asarray(closer, dtype=float).reshape(-1)
    y = np.asarray(farther, dtype=float).reshape(-1)
    if x.size == 0 or y.size == 0:
        return float("nan")
    r = rankdata(np.concatenate([x, y]))[:x.size]            # ranks from the smallest; ties averaged
    u = r.sum() - x.size * (x.size + 1) / 2.0                 # pairs where an x exceeds a y (ties ½)
    return float(1.0 - u / (x.size * y.size))


@dataclass(frozen=True)
class RepeatMeasure:
    """Repeats of the music against the dance (module doc).

    Attributes:
        auc: the repeat AUC.
        strongest_percentile: % of block pairs danced more alike than the strongest repeat.
        strongest_pair: (i, j) the first bars (indices into the measured bars) of its two blocks.
        repeat_pairs, non_repeat_pairs, pairs: how many pairs of each kind.
    """

    auc: float
    strongest_percentile: float
    strongest_pair: tuple
    repeat_pairs: int
    non_repeat_pairs: int
    pairs: int


def repeat_measure(music_blocks: np.ndarray, dance_blocks: np.ndarray, *, min_lag: int = MIN_LAG_BARS,
                   repeat_share: float = REPEAT_SHARE, non_repeat_share: float = NON_REPEAT_SHARE) -> RepeatMeasure:
    """The repeat AUC and the strongest repeat's percentile of block distances (M, M) of music and dance."""
    i, j = block_pairs(music_blocks.shape[0], min_lag)
    if i.size < 2:
        return RepeatMeasure(float("nan"), float("nan"), (-1, -1), 0, 0, int(i.size))
    m = music_blocks[i, j]
    d = dance_blocks[i, j]
    order = np.argsort(m, kind="stable")
    n_rep = max(1, int(round(repeat_share * m.size)))
    n_non = max(1, int(round(non_repeat_share * m.size)))
    rep, non = order[:n_rep], order[m.size - n_non:]
    best = order[0]
    return RepeatMeasure(auc=auc(d[rep], d[non]), strongest_percentile=float(100.0 * np.mean(d < d[best])),
                         strongest_pair=(int(i[best]), int(j[best])), repeat_pairs=int(n_rep),
                         non_repeat_pairs=int(n_non), pairs=int(m.size))


def spearman(a, b) -> float:
    """Spearman's rank correlation of ``a (N,)`` and ``b (N,)`` over the entries finite in both (nan if < 3
    or either is constant)."""
    from scipy.stats import rankdata

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    ra, rb = rankdata(a[ok]), rankdata(b[ok])
    ra -= ra.mean()
    rb -= rb.mean()
    den = np.sqrt(np.sum(ra * ra) * np.sum(rb * rb))
    return float(np.sum(ra * rb) / den) if den > 0 else float("nan")


def loudness_speed(music: BarMusic, speeds) -> float:
    """Spearman's correlation of the bars' loudness and the dance's speed per bar (``speeds (N,)``)."""
    return spearman(music.loudness, speeds)


def twin_share(a: np.ndarray, b: np.ndarray, *, distance: float = TWIN_DISTANCE) -> float:
    """Share of the bars of centred bar windows ``a (Na, S, J, 3)`` with a bar of ``b`` nearer than ``distance``."""
    if a.shape[0] == 0 or b.shape[0] == 0:
        return float("nan")
    return float(np.mean(bar_distances(a, b).min(axis=1) < distance))


def consecutive_pairs(labels) -> np.ndarray:
    """(N − 1, 2) the label pairs of consecutive bars; ``labels (N,)`` or ``(N, k)`` rows (a baseline's
    [source, bar]) are first numbered by row."""
    lab = np.asarray(labels)
    if lab.ndim == 2:
        _, lab = np.unique(lab, axis=0, return_inverse=True)
        lab = lab.reshape(-1)
    lab = lab.astype(np.int64)
    return np.column_stack([lab[:-1], lab[1:]])


def shared_pair_share(a, b) -> float:
    """Share of ``a``'s consecutive bar pairs (every occurrence) that also occur in ``b`` (labels (N,), or rows)."""
    la, lb = np.asarray(a), np.asarray(b)
    if la.ndim == 2:                       # number a's and b's rows together
        _, inv = np.unique(np.concatenate([la, lb]), axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        la, lb = inv[:la.shape[0]], inv[la.shape[0]:]
    pa, pb = consecutive_pairs(la), consecutive_pairs(lb)
    if pa.shape[0] == 0:
        return float("nan")
    seen = {tuple(p) for p in pb.tolist()}
    return float(np.mean([tuple(p) in seen for p in pa.tolist()]))


def path_advantages(path, emission, log_transition, allowed=None) -> tuple[float, float]:
    """(emission, transition): the mean per-bar advantage (nats) of the chosen vocabulary along
    ``path (N,)`` over the mean of the other allowed ones, in the log emission ``emission (N, K)``
    and in the log transition ``log_transition (K, K)`` from the previous bar's choice (bars 1 .. N − 1)."""
    path = np.asarray(path, dtype=np.int64)
    e = np.asarray(emission, dtype=float)
    lt = np.asarray(log_transition, dtype=float)
    allowed = np.ones(e.shape[1], dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    n_alt = allowed.sum() - 1.0                    # the chosen one is allowed
    if n_alt < 1 or path.size < 2:
        return float("nan"), float("nan")
    rows = np.arange(path.size)
    e_chosen = e[rows, path]
    e_alt = (e[:, allowed].sum(axis=1) - e_chosen) / n_alt
    t = lt[path[:-1]]                              # (N - 1, K): from each previous choice
    t_chosen = t[rows[:-1], path[1:]]
    t_alt = (t[:, allowed].sum(axis=1) - t_chosen) / n_alt
    return float(np.mean(e_chosen - e_alt)), float(np.mean(t_chosen - t_alt))


def bar_music_of(y, sr: int, grid, bars) -> BarMusic:
    """``BarMusic`` of samples ``y (n,)`` at ``sr`` for ``bars (N,)`` of ``grid`` (one STFT pass)."""
    from ..music import audio
    from ..music.bar_features import bar_music

    mel, chroma = audio.mel_and_chroma(np.asarray(y, dtype=np.float32), sr)
    return bar_music(mel, chroma, grid, bars, sr=sr)


@dataclass
class SongDance:
    """One dance on one song, measured bar by bar.

    Attributes:
        name: e.g. "armygeddon: model".
        bars: (N,) the measured bars (:func:`whole_bars`).
        windows: (N, S, J, 3) centred bar windows (:func:`bar_windows`).
        speeds: (N,) upper-body speed per bar (:func:`bar_speeds`).
        music: the song's ``BarMusic`` of those bars.
        labels: (M,) or (M, 2) per bar of the whole dance (its vocabularies, or a baseline's [source,
            bar]), for the shared pairs; None for a real dance.
    """

    name: str
    bars: np.ndarray
    windows: np.ndarray
    speeds: np.ndarray
    music: BarMusic
    labels: np.ndarray | None = None


def bar_music_subset(music: BarMusic, keep) -> BarMusic:
    """``music`` on the bars ``keep (N,)`` (bool) selects."""
    keep = np.asarray(keep, dtype=bool)
    return BarMusic(**{f: getattr(music, f)[keep] for f in ("bars", "chroma", "mfcc", "loudness", "flux", "onsets",
                                                           "accents", "coverage")})


def song_dance(name: str, dance: DanceJoints, grid, music: BarMusic, duration: float, labels=None) -> SongDance:
    """A :class:`SongDance` of ``dance`` on the bars of ``music`` that lie wholly inside the song
    [0, ``duration``] and the dance's time."""
    start, end = max(0.0, float(dance.times[0])), min(float(duration), float(dance.times[-1]))
    keep = np.isin(music.bars, whole_bars(grid, start, end))
    bars = music.bars[keep]
    sub = bar_music_subset(music, keep)
    return SongDance(name=name, bars=bars, windows=bar_windows(dance, grid, bars),
                     speeds=bar_speeds(dance, grid, bars), music=sub,
                     labels=None if labels is None else np.asarray(labels))


def structure_row(sd: SongDance) -> dict:
    """The one-dance figures of a :class:`SongDance`: repeat AUC, strongest repeat percentile, loudness–speed."""
    music_blocks = block_distance(music_distance(sd.music), BLOCK_BARS)
    dance_blocks = block_distance(bar_distances(sd.windows), BLOCK_BARS)
    r = repeat_measure(music_blocks, dance_blocks)
    return {"dance": sd.name, "bars": int(sd.bars.size), "repeat_auc": r.auc,
            "strongest_repeat_percentile": r.strongest_percentile,
            "strongest_repeat_bars": [int(sd.bars[k]) for k in r.strongest_pair] if r.pairs >= 2 else [],
            "repeat_pairs": r.repeat_pairs, "block_pairs": r.pairs,
            "loudness_speed_spearman": loudness_speed(sd.music, sd.speeds)}
