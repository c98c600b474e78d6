# SPDX-License-Identifier: GPL-3.0-or-later
"""The replaced-music probe of issue 20: does the music choose the moves?

A song's music is replaced while its beat grid (and length) stay, and the method chooses its moves
again.  Four replacements (:func:`replacements`):

* **reversed**: the samples played backwards;
* **bars shuffled**: the song's whole bars (on its grid) in a seeded random order, the audio before the
  first and after the last whole bar in place;
* **another song**: another song's whole bars, bar k stretched (linear interpolation of the samples)
  onto the song's bar k (cycling through the other song's bars), so its music falls on this grid;
* **constant**: music below the audio level: every feature frame the song's mean MFCC with ΔMFCC 0
  (:func:`constant_features`), and every bar the song's mean bar descriptors
  (:func:`constant_bar_music`; loudness, chroma, ... the same in every bar).

Per replacement: **pairs kept**, the share of the original dance's consecutive pairs (bars n, n + 1) that
the new dance also has anywhere (``structure_measures.shared_pair_share``), and **bars changed**, the
share of bars whose choice differs.  A method that does not listen keeps 100 % and changes 0 %.

:func:`model_listener` chooses with the model through ``pipeline.dance_for_samples`` (samples) or
``Model.generate`` (constant features; a ``bar_music`` argument is passed when ``Model.generate`` takes
one), with the generation options given; :func:`retrieval_listener` is music retrieval's.  Shapes: n samples, F feature frames, N bars.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from .structure_measures import shared_pair_share, whole_bars
from ..music.bar_features import BarMusic

__all__ = ["REPLACEMENTS", "SongMusic", "song_music", "constant_features", "constant_bar_music", "reversed_music",
           "shuffled_bars_music", "other_song_music", "replacements", "kept_and_changed", "probe",
           "model_listener", "retrieval_listener"]

REPLACEMENTS = ("reversed", "bars shuffled", "another song", "constant")
_BAR_FIELDS = ("chroma", "mfcc", "loudness", "flux", "onsets", "accents")


@dataclass(frozen=True)
class SongMusic:
    """A song's music on its beat grid.

    Attributes:
        name: e.g. "armygeddon", "armygeddon: reversed".
        samples: (n,) mono samples at ``audio.SAMPLE_RATE``, or None for music made below the audio level.
        features: its ``audio.FeatureFrames``.
        bar_music: its ``BarMusic`` of the bars generation windows (``generation.song_bars``).
        grid: the song's ``beats.BeatGrid``; duration: its length (s).
    """

    name: str
    samples: np.ndarray | None
    features: object
    bar_music: BarMusic
    grid: object
    duration: float


def song_music(name: str, y, grid, *, duration: float | None = None) -> SongMusic:
    """:class:`SongMusic` of samples ``y (n,)`` at ``audio.SAMPLE_RATE`` on ``grid`` (one STFT pass)."""
    from ..model.generation import song_bars
    from ..music import audio
    from ..music.bar_features import bar_music

    y = np.asarray(y, dtype=np.float32)
    duration = len(y) / audio.SAMPLE_RATE if duration is None else float(duration)
    mel, chroma = audio.mel_and_chroma(y)
    return SongMusic(name=name, samples=y, features=audio.compute_features(y, mel_power=mel),
                     bar_music=bar_music(mel, chroma, grid, song_bars(grid, duration)), grid=grid, duration=duration)


def constant_features(features):
    """``FeatureFrames`` of the same frame times whose every frame is the mean MFCC, ΔMFCC 0."""
    from ..music.audio import FeatureFrames

    v = np.asarray(features.values, dtype=np.float32)
    half = v.shape[1] // 2
    frame = np.concatenate([v[:, :half].mean(axis=0), np.zeros(v.shape[1] - half, dtype=np.float32)])
    return FeatureFrames(values=np.repeat(frame[None].astype(np.float32), v.shape[0], axis=0), times=features.times)


def constant_bar_music(music: BarMusic) -> BarMusic:
    """``music`` with every descriptor replaced by its mean over the bars inside the song (bars and coverage kept)."""
    inside = music.inside if np.any(music.inside) else np.ones(len(music), dtype=bool)
    fields = {f: np.broadcast_to(getattr(music, f)[inside].mean(axis=0), getattr(music, f).shape).copy()
              for f in _BAR_FIELDS}
    return replace(music, **fields)


def _bar_sample_edges(grid, bars, sr: int) -> np.ndarray:
    return np.round(np.asarray(grid.position_to_time(np.r_[bars, bars[-1] + 1].astype(float))) * sr).astype(np.int64)


def _resampled(y: np.ndarray, n: int) -> np.ndarray:
    """``y (m,)`` stretched to ``n`` samples (linear interpolation)."""
    if n <= 0:
        return np.zeros(0, dtype=np.float32)
    x = np.linspace(0.0, max(y.size - 1, 0), n)
    return np.interp(x, np.arange(y.size), y).astype(np.float32)


def reversed_music(song: SongMusic) -> SongMusic:
    """The song played backwards, on its own grid."""
    return song_music(f"{song.name}: reversed", song.samples[::-1].copy(), song.grid, duration=song.duration)


def shuffled_bars_music(song: SongMusic, *, seed: int = 0) -> SongMusic:
    """The song's whole bars in a seeded random order (each stretched onto the slot it lands in)."""
    from ..music import audio

    sr = audio.SAMPLE_RATE
    y = song.samples
    bars = whole_bars(song.grid, 0.0, song.duration)
    out = y.copy()
    if bars.size >= 2:
        edges = np.clip(_bar_sample_edges(song.grid, bars, sr), 0, y.size)
        order = np.random.default_rng(seed).permutation(bars.size)
        for k, src in enumerate(order):
            out[edges[k]:edges[k + 1]] = _resampled(y[edges[src]:edges[src + 1]], edges[k + 1] - edges[k])
    return song_music(f"{song.name}: bars shuffled", out, song.grid, duration=song.duration)


def other_song_music(song: SongMusic, other: SongMusic) -> SongMusic:
    """``other``'s whole bars on ``song``'s grid (bar k onto bar k, cycling), its audio before its first
    whole bar before the song's first, and after its last after the song's last (cut or silence-padded)."""
    from ..music import audio

    sr = audio.SAMPLE_RATE
    n = song.samples.size
    out = np.zeros(n, dtype=np.float32)
    bars = whole_bars(song.grid, 0.0, song.duration)
    obars = whole_bars(other.grid, 0.0, other.duration)
    oy = other.samples
    if bars.size and obars.size:
        edges = np.clip(_bar_sample_edges(song.grid, bars, sr), 0, n)
        oedges = np.clip(_bar_sample_edges(other.grid, obars, sr), 0, oy.size)
        head = oy[max(0, oedges[0] - edges[0]):oedges[0]]
        out[edges[0] - head.size:edges[0]] = head
        for k in range(bars.size):
            src = k % obars.size
            out[edges[k]:edges[k + 1]] = _resampled(oy[oedges[src]:oedges[src + 1]], edges[k + 1] - edges[k])
        tail = oy[oedges[-1]:oedges[-1] + (n - edges[-1])]
        out[edges[-1]:edges[-1] + tail.size] = tail
    return song_music(f"{song.name}: {other.name} on its grid", out, song.grid, duration=song.duration)


def replacements(song: SongMusic, other: SongMusic | None, *, seed: int = 0) -> dict[str, SongMusic]:
    """{replacement: :class:`SongMusic`} of :data:`REPLACEMENTS` (no "another song" without ``other``)."""
    out = {"reversed": reversed_music(song), "bars shuffled": shuffled_bars_music(song, seed=seed)}
    if other is not None:
        out["another song"] = other_song_music(song, other)
    out["constant"] = SongMusic(name=f"{song.name}: constant", samples=None,
                                features=constant_features(song.features),
                                bar_music=constant_bar_music(song.bar_music), grid=song.grid,
                                duration=song.duration)
    return out


def kept_and_changed(original, new) -> tuple[float, float]:
    """(share of ``original``'s consecutive pairs that ``new`` also has, share of bars whose label changed);
    labels ``(N,)`` or rows ``(N, k)`` per bar, both on the same bars."""
    a, b = np.asarray(original), np.asarray(new)
    if a.shape != b.shape:
        raise ValueError(f"the two dances must label the same bars: {a.shape} vs {b.shape}")
    changed = np.any(a != b, axis=1) if a.ndim == 2 else a != b
    return shared_pair_share(a, b), float(np.mean(changed)) if changed.size else float("nan")


Listener = Callable[[SongMusic], np.ndarray]


def probe(listener: Listener, song: SongMusic, other: SongMusic | None, *, seed: int = 0,
          original=None, replaced: dict | None = None) -> dict:
    """``{replacement: {"pairs_kept", "bars_changed"}}`` of ``listener`` (music -> (N,) labels per bar) on
    ``song`` and its :func:`replacements` (``replaced``, if already made); ``original`` = the listener's labels
    of ``song`` if known.  A replacement the listener refuses (``ValueError``) gets nan and its ``"note"``."""
    base = listener(song) if original is None else np.asarray(original)
    out = {}
    for name, music in (replaced if replaced is not None else replacements(song, other, seed=seed)).items():
        try:
            labels = listener(music)
        except ValueError as exc:               # e.g. an option the constant-music path cannot apply
            out[name] = {"pairs_kept": float("nan"), "bars_changed": float("nan"), "note": str(exc)}
            continue
        kept, changed = kept_and_changed(base, labels)
        out[name] = {"pairs_kept": kept, "bars_changed": changed}
    return out


def model_listener(model, options: dict | None = None) -> Listener:
    """The model's vocabulary per bar: samples through ``pipeline.dance_for_samples(…, beats=grid,
    **options)``, constant music through ``Model.generate`` with the song's constant features (and
    ``bar_music=`` the constant bar descriptors when ``Model.generate`` takes it), given the ``options``
    ``Model.generate`` takes (the others are named in ``ValueError`` if any; none are dropped silently)."""
    from ..pipeline import dance_for_samples, resolve_model

    the_model = resolve_model(model)
    options = dict(options or {})
    params = inspect.signature(the_model.generate).parameters

    def listen(music: SongMusic) -> np.ndarray:
        if music.samples is not None:
            return dance_for_samples(music.samples, _sample_rate(), beats=music.grid, model=the_model,
                                     **options).vocab
        unknown = sorted(k for k in options if k not in params)
        if unknown:
            raise ValueError(f"Model.generate does not take {', '.join(unknown)}: the constant-music probe "
                             "cannot apply them")
        extra = {"bar_music": music.bar_music} if "bar_music" in params else {}
        return the_model.generate(music.features, music.grid, music.duration, **options, **extra).vocab
    return listen


def _sample_rate() -> int:
    from ..music import audio

    return audio.SAMPLE_RATE


def retrieval_listener(sources: Sequence) -> Listener:
    """Music retrieval's [source, bar] per bar (``baselines.retrieval_choices`` on the music's feature windows)."""
    from . import baselines
    from ..model.generation import song_bars
    from ..model.windows import feature_windows

    def listen(music: SongMusic) -> np.ndarray:
        bars = song_bars(music.grid, music.duration)
        return baselines.retrieval_choices(sources, feature_windows(music.features, music.grid, bars))
    return listen

