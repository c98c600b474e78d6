# SPDX-License-Identifier: GPL-3.0-or-later
"""The methods an evaluation compares: the model (posterior means or sampled), cut-and-paste,
music-similarity retrieval (:mod:`.baselines`) and the real dance.

All are cross-faded by :mod:`..model.blend` over beats 3–4 exactly as generation does.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from . import baselines
from ..model import blend
from ..model.beat_accent import accented_positions
from .folds import MUSIC_DIM, EvalDance, TrainedModel, _grid_t

__all__ = ["RealMethod", "PastedMethod", "ModelMethod", "sample_prior_sequence", "classify_windows"]


class RealMethod:
    """The held-out dance itself."""

    key = "real"
    label = "real dance"

    def __init__(self, target: EvalDance):
        self.target = target
        self.labels = None

    def render(self, times) -> np.ndarray:
        return self.target.pose_at(np.asarray(times, dtype=float))


class PastedMethod:
    """A baseline: fixed choices of training windows, pasted at any frame times."""

    def __init__(self, key: str, label: str, sources: Sequence[baselines.SourceDance], choices,
                 target: EvalDance):
        self.key = key
        self.label = label
        self.sources = list(sources)
        self.choices = np.asarray(choices, dtype=int)
        self.target = target
        self.labels = self.choices

    def render(self, times) -> np.ndarray:
        return baselines.paste_windows(self.sources, self.choices, self.target.grid, self.target.bars,
                                       np.asarray(times, dtype=float))


class ModelMethod:
    """The model's dance on a target's grid: a vocabulary per bar, then posterior means (+ variation) at any times.

    With music (the target has a song and the model learnt P(z | v)) the
    vocabularies are chosen from the target's music windows, bar music and tempo exactly as
    :meth:`..model.generation.Model.generate` does (:meth:`~..model.generation.Model.decode`: the
    song's plan from its structure, Viterbi with no vocabulary recurring within a few bars, the
    speed prior at the target's tempo; repeats danced the same), and its windows are sampled at the beat-accented positions
    (:func:`..model.beat_accent.accented_positions` with the model's ``beat_accent``).
    Its feet are planted (``plant``, as :func:`..pipeline.generate_dance` plants them) by
    :func:`.protocol.render_method` at the frame times.  Without music (a music-free model or target) the music
    emission is the same for every vocabulary and the tempo and the HMM decide.
    ``sequence="prior sample"`` draws the sequence from the HMM prior (initial and
    transition probabilities) with the run's seed instead.  Each
    window's poses come from :meth:`~..model.generation.Model.window_poses` with one
    generator seeded by ``seed`` drawn window by window, cross-faded by
    :mod:`..model.blend`, exactly as in generation.
    """

    plant = True

    def __init__(self, key: str, label: str, trained: TrainedModel, target: EvalDance, *, seed: int,
                 variation: float, sequence: str = "auto"):
        self.key = key
        self.label = label
        self.model = trained.model
        self.target = target
        self.seed = int(seed)
        self.variation = float(variation)
        n = target.bars.size
        s = _grid_t().size
        self.uses_music = target.music_windows is not None and not trained.music_free
        if self.uses_music:
            music = np.asarray(target.music_windows, dtype=float)
            inside = np.ones((n, s), dtype=bool)
        else:
            music = np.zeros((n, s, MUSIC_DIM))
            inside = np.zeros((n, s), dtype=bool)
        tables = getattr(self.model, "tables", None)
        if sequence == "auto":
            sequence = "viterbi"
        self.sequence = sequence
        if sequence == "prior sample":
            self.labels = sample_prior_sequence(tables.log_initial, tables.log_transition, n, seed=self.seed)
        elif sequence == "viterbi":
            from ..model.windows import bar_durations

            decode = getattr(self.model, "decode", None)
            bar_music = getattr(target, "bar_music", None) if self.uses_music else None
            if decode is not None:
                labels, self.plan, _ = decode(music, inside, bar_durations(target.grid, target.bars),
                                              bar_music=bar_music)
                self.labels = np.asarray(labels)
            else:                                   # a stand-in model of the tests
                self.labels = np.asarray(self.model.choose_vocabularies(
                    music, inside, bar_durations(target.grid, target.bars)))
        else:
            raise ValueError(f"sequence must be 'auto', 'viterbi' or 'prior sample', got {sequence!r}")

    def render(self, times) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        positions = accented_positions(self.target.grid, times, getattr(self.model, "beat_accent", 0.0))
        frames = blend.window_frames(positions, self.target.bars)
        rng = np.random.default_rng(self.seed)
        poses = [self.model.window_poses(int(v), t, variation=self.variation, rng=rng)
                 for v, (_, t) in zip(self.labels, frames)]
        return blend.blend_windows(times.size, frames, poses)

    plan = None                                  # the song's plan the labels followed (``song_plan``), if any


def sample_prior_sequence(log_initial, log_transition, n: int, *, seed: int) -> np.ndarray:
    """(n,) a vocabulary sequence drawn from a Markov chain (log initial (K,), log transition (K, K))."""
    rng = np.random.default_rng([int(seed), 7919])
    p0 = np.exp(np.asarray(log_initial, dtype=float))
    pt = np.exp(np.asarray(log_transition, dtype=float))
    out = np.empty(int(n), dtype=np.int64)
    for i in range(int(n)):
        p = p0 if i == 0 else pt[out[i - 1]]
        out[i] = rng.choice(p.size, p=p / p.sum())
    return out


def classify_windows(model, pose_windows) -> np.ndarray | None:
    """(N,) the model's vocabulary that best explains each real window (highest predictive density), or None."""
    try:
        from ..model.standardization import align_pose_windows

        z = model.pose_standardizer.transform(align_pose_windows(pose_windows, model.quat_reference))
        return np.argmax(model.vocab.log_predictive(model.grid_t, z), axis=1)
    except AttributeError:
        classify = getattr(model, "classify_windows", None)
        return None if classify is None else np.asarray(classify(pose_windows))
