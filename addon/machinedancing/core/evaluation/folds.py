# SPDX-License-Identifier: GPL-3.0-or-later
"""What the evaluation runs on: the dances (baked once), the folds, the model trained per fold.

* **Folds.**  Leave-one-dance-out over the manifest's dances: train on the
  others, generate on the held-out dance's beat grid (and, for a dance with a
  song, on its music).  Every dance with a song is also split by time: train
  on its first two thirds of bars, generate its last third (one bar left out
  between the two, so no training window overlaps a test window).

Everything a run needs is baked once per dance (VMD → poses at exact
fractional frames, :func:`..motion.bake.bake_motion`), so the model is the only thing
trained per fold and seed.  Shapes: N bars (windows), S window samples, 79 pose dims.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from . import baselines
from ..motion.vmd_layout import VMD_FPS

__all__ = ["EVAL_FPS", "DEFAULT_SEEDS", "DEFAULT_VARIATION", "TIME_SPLIT_FRACTION", "MUSIC_DIM", "EvalDance",
           "load_dances", "Fold", "make_folds", "TrainedModel", "default_train_model"]


EVAL_FPS = 30.0


DEFAULT_SEEDS = 3


#: Scale of the posterior sample added for the "model, sampled" row.
DEFAULT_VARIATION = 0.5


#: The time split: this fraction of a song's bars trains, the rest is generated.
TIME_SPLIT_FRACTION = 2.0 / 3.0


MUSIC_DIM = 32


Progress = Callable[[float, str], None]


def _no_progress(fraction: float, message: str = "") -> None:
    return None


@dataclass
class EvalDance:
    """One dance, ready for every fold.

    Attributes:
        name: label.
        grid: beat grid; its time axis is the one ``pose_at`` takes (song seconds
            for a dance with a song, the dance's own seconds, VMD frame / 30, otherwise).
        bars: (N,) consecutive bars whose whole window lies inside the dance (and song).
        pose_at: ``times (K,) -> (K, 79)`` the dance's poses (exact bake).
        pose_windows: (N, S, 79) poses on the window grid (``pose_at`` at the window times).
        music_windows: (N, S, 32) feature windows, or None (no song).
        info: facts for the report (grid source, tempo, offset ...).
        span: (start, end) seconds on ``grid``'s axis of the motion's frames (its keys), or None
            (unknown: the windows' span).
        bar_music: the song's ``music.bar_features.BarMusic`` of ``bars``, or None (no song).
    """

    name: str
    grid: object
    bars: np.ndarray
    pose_at: Callable[[np.ndarray], np.ndarray]
    pose_windows: np.ndarray
    music_windows: np.ndarray | None = None
    info: dict = field(default_factory=dict)
    span: tuple | None = None
    bar_music: object = None

    @property
    def has_music(self) -> bool:
        return self.music_windows is not None

    def restrict(self, keep_bars, suffix: str) -> "EvalDance":
        """The same dance on a subset of its bars (a consecutive run)."""
        keep = np.isin(self.bars, np.asarray(keep_bars))
        music = None
        if self.bar_music is not None:
            from ..music.bar_features import BarMusic

            music = BarMusic(**{f: getattr(self.bar_music, f)[keep] for f in BarMusic.__dataclass_fields__})
        return EvalDance(name=f"{self.name} {suffix}", grid=self.grid, bars=self.bars[keep],
                         pose_at=self.pose_at, pose_windows=self.pose_windows[keep],
                         music_windows=None if self.music_windows is None else self.music_windows[keep],
                         info=dict(self.info, part=suffix), span=self.span, bar_music=music)

    def training_dance(self):
        from ..model.fitting import TrainingDance

        from ..model.windows import bar_durations

        return TrainingDance(name=self.name, bars=np.asarray(self.bars), pose_windows=self.pose_windows,
                             music_windows=self.music_windows, info={},
                             bar_seconds=bar_durations(self.grid, self.bars))

    def source(self) -> baselines.SourceDance:
        return baselines.SourceDance(name=self.name, grid=self.grid, bars=np.asarray(self.bars),
                                     pose_at=self.pose_at, music_windows=self.music_windows)


def _grid_t() -> np.ndarray:
    from ..model.windows import GRID_T

    return GRID_T


def load_dances(manifest_or_dir, *, progress: Progress | None = None) -> list[EvalDance]:
    """Every dance of a training manifest (or folder), baked once, with its grid and music windows.

    The windows are training's own (:func:`..model.training_data.dance_windows`): a beats file or
    detected beats for a song (the motion's grid is the song's shifted by
    ``audio_offset_frames``), BPM + downbeat frame, or estimated from the motion; only
    bars whose whole window lies inside the dance (and song) count, and at least two.
    ``pose_at`` bakes the VMD at the frames a song time maps to.

    Raises:
        UserInputError: a manifest, VMD, song or grid that cannot be used.
    """
    from .. import manifest as manifest_mod
    from ..errors import TrainingDataError
    from ..model.training_data import dance_windows

    progress = progress or _no_progress
    training_set = manifest_mod.load_training_set(manifest_or_dir)
    out = []
    n = len(training_set.dances)
    for i, spec in enumerate(training_set.dances):
        progress(i / n, f"reading {spec.name}")
        d = dance_windows(spec, progress=lambda f, m="", i=i: progress((i + min(max(f, 0.0), 1.0)) / n, m))
        if d.bars.size < 2:
            raise TrainingDataError(f"{spec.motion_file}: fewer than two whole windows of {spec.name!r} fit its grid; "
                                    f"check its grid, offset and start/end frames")
        info = {"vmd" if spec.vmd is not None else "bvh": spec.motion_file.name,
                "frames": f"{d.first_frame:g}-{d.last_frame:g}",
                **({"audio": spec.audio.name} if spec.audio is not None else {}), **d.info}
        out.append(EvalDance(name=spec.name, grid=d.grid, bars=d.bars, pose_at=d.pose_at,
                             pose_windows=d.pose_windows, music_windows=d.music_windows, info=info,
                             span=((d.first_frame - d.offset_frames) / VMD_FPS,
                                   (d.last_frame - d.offset_frames) / VMD_FPS), bar_music=d.bar_music))
    progress(1.0, f"{len(out)} dances")
    return out


@dataclass
class Fold:
    """One train / generate split.

    Attributes:
        name: e.g. "leave out galaxias", "wavefile: last third".
        kind: "leave-one-out" or "time split".
        target: the dance (part) generated for; its bars, grid and music.
        train: the training dances (parts).
    """

    name: str
    kind: str
    target: EvalDance
    train: list[EvalDance]


def make_folds(dances: Sequence[EvalDance], *, time_split: bool = True,
               fraction: float = TIME_SPLIT_FRACTION) -> list[Fold]:
    """Leave-one-dance-out folds (when there are ≥ 2 dances), then a time split per dance with music."""
    folds = []
    if len(dances) >= 2:
        for i, d in enumerate(dances):
            folds.append(Fold(name=f"leave out {d.name}", kind="leave-one-out", target=d,
                              train=[o for j, o in enumerate(dances) if j != i]))
    if time_split:
        for d in dances:
            if not d.has_music or d.bars.size < 8:
                continue
            k = int(math.floor(fraction * d.bars.size))
            split_bar = int(d.bars[k])
            train_bars = d.bars[d.bars <= split_bar - 2]  # window of bar b ends at b + 1 <= split - 0.5
            test_bars = d.bars[k:]
            folds.append(Fold(name=f"{d.name}: last third", kind="time split",
                              target=d.restrict(test_bars, "last third"),
                              train=[d.restrict(train_bars, "first two thirds")]))
    return folds


@dataclass
class TrainedModel:
    """A model trained for one fold and seed, and whether it can use music."""

    model: object
    music_free: bool
    seconds: float
    note: str = ""


def default_train_model(train: Sequence[EvalDance], *, seed: int, n_vocab: int | None,
                        n_music: int | None) -> TrainedModel:
    """Fit :func:`..model.fitting.fit_model` on the fold's training windows.

    A training set without any song (leaving out the only dance that has one)
    cannot learn P(z | v): the model is then fitted with one constant music
    window stream (a single music cluster, so every vocabulary explains any
    music equally) and generates from the HMM prior alone — it is "music-free".
    """
    from ..model.fitting import fit_model

    t0 = time.perf_counter()
    dances = [d.training_dance() for d in train]
    music_free = not any(d.music_windows is not None for d in dances)
    note = ""
    if music_free:
        first = dances[0]
        first.music_windows = np.zeros(first.pose_windows.shape[:2] + (MUSIC_DIM,))
        n_music = 1
        note = "no training dance has a song: music-free model (HMM prior only)"
    total = sum(d.pose_windows.shape[0] for d in dances)
    k = None if n_vocab is None else max(1, min(int(n_vocab), total // 3))
    if k is not None and k < n_vocab:
        note = (note + "; " if note else "") + f"K capped at {k} (a third of the {total} training windows)"
    if n_music is not None and not music_free:
        music_total = sum(d.music_windows.shape[0] for d in dances if d.music_windows is not None)
        n_music = max(1, min(int(n_music), music_total // 3))
    model = fit_model(dances, _grid_t(), n_vocab=k, n_music=n_music, seed=seed)
    return TrainedModel(model=model, music_free=music_free, seconds=time.perf_counter() - t0, note=note)
