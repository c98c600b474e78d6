# SPDX-License-Identifier: GPL-3.0-or-later
"""The MachineDancing model: what a trained model holds, and generating a dance with it.

What a model holds (everything generation needs, nothing per training window):

- the shared window grid ``GRID_T (S,)``;
- the dance vocabularies v (K): per vocabulary θ = (log σ², log λ, log a²), the window
  count M and the mean window ȳ (S, 79) of its standardised windows: the GP
  posterior depends on the data only through (M, ȳ) (``gp_posterior.GridPosterior``);
- the music clusters z (Kz): the same for standardised (S, 32) feature windows;
- the HMM counts (occurrences, transitions, co-occurrences of v and z) and the
  additive smoothing that turns them into tables (``hmm``);
- the standardisation of poses and of music features, and the quaternion
  reference hemispheres (:mod:`.standardization`);
- metadata: format version, feature and window settings, K, Kz, the training
  summary, the training data's terms.

Generation (paper §2.5).  Per bar of the new song the music window is scored
by every music cluster (its GP predictive density), mixed by P(z|v) (eq. 11),
Viterbi picks the vocabulary sequence (eq. 13), and each window's motion is its
vocabulary's posterior mean at the song's own frame times (frames mapped into
the window's normalised time by that bar's beats), plus ``variation`` × (a
seeded posterior sample − the mean).  :mod:`.blend` cross-fades the windows.

File: one ``.npz`` (see :data:`ARRAY_SPEC`), written atomically by :meth:`Model.save`;
:func:`.model_file.load_model` reads and checks it.  :func:`.fitting.fit_model` fits a
model from training windows.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import beat_accent as beat_accent_mod, blend, hmm, music_link
from .bar_rendering import BarRendering, frame_positions, render_windows
from .song_plan import Direction, SongPlan, plan_song
from ..motion import quat
from ..errors import ModelFileError
from ..fileio import savez_atomic
from ..motion.skeleton import POSE_BONES, POSE_ROTATION_BONES
from .gp_clusters import GpClusters
from .standardization import Standardizer, normalise_music

__all__ = [
    "FORMAT_NAME", "FORMAT_VERSION", "DATA_TERMS_UNKNOWN", "TrainingLabels", "GeneratedDance", "Model",
    "song_bars",
]

FORMAT_NAME = "machinedancing-model"
#: 2: bounded noise, vocabularies split until they move, the speed target (``speed_target``)
#: and the generation settings in the metadata; 1: the first format (no longer read).
FORMAT_VERSION = 2


MUSIC_DIM = 32
#: Generation never uses a vocabulary of fewer unique windows than this: a
#: vocabulary of one window generates (almost) that window, a copy.
MIN_GENERATED_MEMBERS = 2
#: Generation: a vocabulary used in the last NO_REPEAT_BARS bars costs REPEAT_COST nats
#: more (``hmm.varied_viterbi``), looking VITERBI_HORIZON bars ahead.  3 nats outweighs
#: what makes a path cycle (an observed transition is about 2.4 nats more likely than an
#: unobserved one, a vocabulary that follows itself 1.6 nats more than others) but not
#: music that clearly asks for the same move (a music cluster seen with one vocabulary
#: 15 times and never with another: 5 nats).  32 bars: a move comes back after a
#: chorus, not within one (8 bars gave cycles of 9-15 vocabularies over a 3-minute song,
#: 32 bars 35-46 distinct vocabularies per song).
NO_REPEAT_BARS = 32
REPEAT_COST = 3.0
VITERBI_HORIZON = 4
#: A vocabulary used in a section of another letter costs this much more (``hmm.varied_viterbi``).
CONTRAST_COST = 3.0
#: A bar whose music repeats an earlier bar's favours that bar's vocabulary by this much (times the
#: vocabulary's unpaired share): more than any transition or emission of the bundled model, so
#: repeats are danced alike, while a vocabulary the mixture knows well still follows its music.
COPY_BONUS = 12.0
#: A vocabulary at a bar whose music recalls earlier bars costs this many nats per unit of its
#: mean distance (``model.vocabulary_distance``, about 1 for typical pairs) to their moves.
RECALL_COST = 6.0

#: Used when the training data's terms are not known (a folder of dances).
DATA_TERMS_UNKNOWN = ("The terms of the training data were not recorded: check the licences of the "
                      "dances and songs this model was trained from before sharing it or its output.")

Progress = Callable[[float, str], None]


def _no_progress(fraction: float, message: str) -> None:
    return None


# ----------------------------------------------------------------------------- standardisation


# ----------------------------------------------------------------------------- GP clusters


# ----------------------------------------------------------------------------- training


@dataclass(frozen=True)
class TrainingLabels:
    """The labels hard EM gave the training windows (kept on a freshly fitted model, not saved).

    ``names`` per dance; ``vocab`` per dance (N_i,) int; ``music`` per dance (N_i,) int or None.
    """

    names: tuple
    vocab: tuple
    music: tuple


# ----------------------------------------------------------------------------- generation

@dataclass
class GeneratedDance:
    """A generated dance.

    Attributes:
        pose: (T, 79) float32 poses (unit quaternions) at ``times``.
        times: (T,) seconds, i / fps from the song's time 0.
        fps: frames per second.
        grid: the song's beat grid (``beats.BeatGrid``).
        bars: (N,) int the bars whose windows were generated.
        vocab: (N,) int the vocabulary chosen for each bar.
        duration: the song's length in seconds.
        emission: (N, K) the log music emission the path was decoded with (every music term;
            None where not recorded).
        plan: the :class:`.song_plan.SongPlan` the dance followed (None where not recorded).
        rendering: the ``bar_rendering.BarRendering`` of its bars (vocabulary, draw, mirror, vary per
            bar; None where not recorded).
        beat_accent: the beat accent α it was rendered with (None where not recorded).
        feet: the planted feet (``motion.foot_planting.PlantedFeet``: contacts, where the IK bones
            go) when ``pose`` was planted (``pipeline.generate_dance``), else None.
        unsure_beats: (first, last) seconds of each stretch of detected beats of low confidence
            (``beats.BeatTracking.unsure_spans``); empty when the beats were given or all sure.
    """

    pose: np.ndarray
    times: np.ndarray
    fps: float
    grid: object
    bars: np.ndarray
    vocab: np.ndarray
    duration: float
    emission: np.ndarray | None = None
    plan: SongPlan | None = None
    feet: object = None
    rendering: object = None
    beat_accent: float | None = None
    unsure_beats: list = field(default_factory=list)


def single_threaded_blas():
    """A context in which BLAS uses one thread: :func:`.gp.single_threaded_blas` (re-entrant;
    a no-op without threadpoolctl), imported when used so that loading this module stays light.

    Generation multiplies many small matrices (48 × 79, 80 × 48); BLAS threads
    only add synchronisation there, and on a busy 2-core machine they made
    sampling several times slower.
    """
    from .gp import single_threaded_blas as limit
    return limit()


class Laps:
    """Adds the seconds since the previous call to ``timings[name]`` (does nothing for None)."""

    def __init__(self, timings: dict | None):
        self.timings = timings
        self.t = time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        if self.timings is not None:
            self.timings[name] = self.timings.get(name, 0.0) + now - self.t
        self.t = now


def song_bars(grid, duration: float) -> np.ndarray:
    """(N,) consecutive bars whose windows [n - 0.5, n + 1) overlap the song [0, duration]."""
    p0 = float(grid.time_to_position(0.0))
    p1 = float(grid.time_to_position(duration))
    lo = int(math.floor(p0))
    hi = int(math.ceil(p1 + 0.5)) - 1
    return np.arange(lo, max(hi, lo) + 1)


# ----------------------------------------------------------------------------- the model

#: Arrays of a model file: name -> (dtype kind, shape with symbols S, K, Kz, D=79, Dm=32, B=20, R=19).
ARRAY_SPEC: dict[str, tuple[str, tuple]] = {
    "format": ("U", ()),
    "format_version": ("i", ()),
    "metadata_json": ("U", ()),
    "grid_t": ("f", ("S",)),
    "pose_bones": ("U", ("B",)),
    "quat_reference": ("f", ("R", 4)),
    "pose_mean": ("f", ("D",)),
    "pose_std": ("f", ("D",)),
    "music_mean": ("f", ("Dm",)),
    "music_std": ("f", ("Dm",)),
    "vocab_theta": ("f", ("K", 3)),
    "vocab_count": ("i", ("K",)),
    "vocab_mean_window": ("f", ("K", "S", "D")),
    "vocab_generated": ("i", ("K",)),
    "vocab_spread": ("f", ("K",)),
    "music_theta": ("f", ("Kz", 3)),
    "music_count": ("i", ("Kz",)),
    "music_mean_window": ("f", ("Kz", "S", "Dm")),
    "occurrence_counts": ("f", ("K",)),
    "transition_counts": ("f", ("K", "K")),
    "cooccurrence_counts": ("f", ("K", "Kz")),
    "smoothing": ("f", (3,)),
    "speed_target": ("f", (2,)),
}


class Model:
    """A trained MachineDancing model (see the module docstring)."""

    def __init__(self, *, grid_t, vocab: GpClusters, music: GpClusters, counts: hmm.HmmCounts,
                 smoothing, quat_reference, pose_standardizer: Standardizer,
                 music_standardizer: Standardizer, metadata: dict, path: Path | None = None,
                 speed_target=None):
        self.grid_t = np.asarray(grid_t, dtype=float)
        self.vocab = vocab
        self.music = music
        self.counts = counts
        self.smoothing = np.asarray(smoothing, dtype=float)
        self.quat_reference = np.asarray(quat_reference, dtype=float)
        self.pose_standardizer = pose_standardizer
        self.music_standardizer = music_standardizer
        self.metadata = metadata
        self.path = path
        self.training_labels: TrainingLabels | None = None
        self.music_normalisation = str(metadata.get("music_normalisation", "song-mean"))
        #: (log of the training windows' mean upper-body speed in units / s, log tolerance);
        #: tolerance 0: no target (no training dance had a known tempo)
        self.speed_target = np.zeros(2) if speed_target is None else np.asarray(speed_target, dtype=float)
        generation = metadata.get("generation", {}) if isinstance(metadata.get("generation"), dict) else {}
        self.min_generated_members = int(generation.get("min_members", MIN_GENERATED_MEMBERS))
        self.no_repeat_bars = int(generation.get("no_repeat_bars", NO_REPEAT_BARS))
        self.viterbi_horizon = int(generation.get("horizon_bars", VITERBI_HORIZON))
        self.repeat_cost = float(generation.get("repeat_cost", REPEAT_COST))
        #: α of the beat accent warp generation uses unless told (``beat_accent.accented_positions``)
        self.beat_accent = beat_accent_mod.check_beat_accent(
            generation.get("beat_accent", beat_accent_mod.DEFAULT_BEAT_ACCENT))
        self._tables: hmm.HmmTables | None = None
        self._vocab_speed: np.ndarray | None = None
        self._vocab_distance: np.ndarray | None = None

    # -- facts
    @property
    def n_vocab(self) -> int:
        return self.vocab.num_clusters

    @property
    def n_music(self) -> int:
        return self.music.num_clusters

    @property
    def tables(self) -> hmm.HmmTables:
        if self._tables is None:
            s = self.smoothing
            self._tables = hmm.tables_from_counts(self.counts, initial_smoothing=s[0],
                                                  transition_smoothing=s[1], music_smoothing=s[2])
        return self._tables

    @property
    def data_terms(self) -> str:
        return str(self.metadata.get("data_terms", DATA_TERMS_UNKNOWN))

    def describe(self) -> str:
        """A few lines for ``info``: version, K, Kz, training data and terms."""
        m = self.metadata
        tr = m.get("training", {})
        lines = [f"MachineDancing model, format version {m.get('format_version')}"
                 + (f": {self.path}" if self.path else ""),
                 f"dance vocabularies K = {self.n_vocab} (windows per vocabulary: "
                 f"{', '.join(str(int(c)) for c in self.vocab.count)})",
                 f"music clusters Kz = {self.n_music}",
                 f"window grid: {self.grid_t.size} samples over bar positions [-0.5, 1.0)"]
        if tr:
            lines.append(f"trained from {len(tr.get('dances', []))} dance(s), {tr.get('windows')} windows "
                         f"({tr.get('music_windows')} with music), seed {tr.get('seed')}, "
                         f"{tr.get('training_seconds')} s, created {m.get('created_utc')}")
            for d in tr.get("dances", []):
                extra = ", ".join(f"{k} {v}" for k, v in d.items() if k not in ("name",))
                lines.append(f"  - {d.get('name')}: {extra}")
        lines.append(f"data terms: {self.data_terms}")
        return "\n".join(lines)

    # -- generation
    def music_log_likelihood(self, music_windows: np.ndarray, inside: np.ndarray | None = None) -> np.ndarray:
        """log P(M_n | z) for raw feature windows ``(N, S, 32)``: (N, Kz).

        ``inside (N, S)`` bool marks grid samples that lie inside the song; a
        window partly outside is scored on its inside samples only, and one
        wholly outside gets 0 for every cluster (no evidence).
        """
        if inside is None:
            inside = np.ones(np.shape(music_windows)[:2], dtype=bool)
        z = normalise_music(music_windows, self.music_standardizer, self.music_normalisation, inside)
        n = z.shape[0]
        full = np.all(inside, axis=1)
        out = np.zeros((n, self.n_music))
        if np.any(full):
            out[full] = self.music.log_predictive(self.grid_t, z[full])
        posts = self.music.posteriors(self.grid_t)
        for i in np.flatnonzero(~full & np.any(inside, axis=1)):
            t = self.grid_t[inside[i]]
            out[i] = [p.log_predictive_at(t, z[i][inside[i]][None])[0] for p in posts]
        return out

    def music_emission(self, music_windows: np.ndarray, inside: np.ndarray | None = None) -> np.ndarray:
        """(N, K) log P(M_n | v): the mixture-GP emission of eq. (11) for raw feature windows (N, S, 32)."""
        return hmm.music_emission(self.music_log_likelihood(music_windows, inside),
                                  self.tables.log_music_given_vocab)

    @property
    def generated_vocabularies(self) -> np.ndarray:
        """(K,) bool: the vocabularies generation may use (:func:`copy_free_vocabularies`);
        all of them when none qualifies (a tiny model)."""
        allowed = self.vocab.generated
        if allowed is None:
            allowed = self.vocab.count >= self.min_generated_members
        allowed = np.asarray(allowed, dtype=bool)
        return allowed if np.any(allowed) else np.ones_like(allowed)

    @property
    def vocabulary_speed_per_bar(self) -> np.ndarray:
        """(K,) upper-body speed of each vocabulary's posterior-mean window, units per bar."""
        if self._vocab_speed is None:
            from .energy import window_speed_per_bar

            windows = np.stack([self.window_poses(v, self.grid_t) for v in range(self.n_vocab)])
            self._vocab_speed = window_speed_per_bar(windows, float(np.median(np.diff(self.grid_t))))
        return self._vocab_speed

    @property
    def vocabulary_distance(self) -> np.ndarray:
        """(K, K) how different the generated vocabularies' moves look (``move_distance``), divided by
        the median over pairs of them (about 1 for typical pairs; 0 for the others)."""
        if self._vocab_distance is None:
            from .move_distance import vocabulary_distance

            generated = np.flatnonzero(self.generated_vocabularies)
            d = vocabulary_distance(self, generated)
            sub = d[np.ix_(generated, generated)]
            median = float(np.median(sub[~np.eye(generated.size, dtype=bool)])) if generated.size > 1 else 1.0
            self._vocab_distance = d / (median if median > 0 else 1.0)
        return self._vocab_distance

    @property
    def unpaired_share(self) -> np.ndarray:
        """(K,) how little paired music each vocabulary was danced with (``music_link.unpaired_share``):
        the weight of what needs no pairs (the intensity link, the song's structure) on it."""
        return music_link.unpaired_share(self.counts.cooccurrence.sum(axis=1))

    @property
    def vocabulary_energy_rank(self) -> np.ndarray:
        """(K,) each vocabulary's speed as a quantile among the generated ones (``music_link``)."""
        return music_link.vocabulary_energy_rank(self.vocabulary_speed_per_bar, self.generated_vocabularies)

    def music_emissions(self, music_windows: np.ndarray, inside: np.ndarray | None,
                        plan: SongPlan | None) -> np.ndarray:
        """(N, K) every music term of the emission: eq. (11), plus the intensity link
        (``music_link.intensity_emission``) when the plan has the bars' intensity."""
        emission = self.music_emission(music_windows, inside)
        if plan is not None and plan.intensity is not None:
            weights = music_link.INTENSITY_WEIGHT * self.unpaired_share
            emission = emission + music_link.intensity_emission(plan.intensity, self.vocabulary_energy_rank,
                                                                weights)
        return emission

    def decode(self, music_windows: np.ndarray, inside: np.ndarray | None, bar_seconds: np.ndarray | None, *,
               bar_music=None, direction: Direction = Direction()) -> tuple[np.ndarray, SongPlan, np.ndarray]:
        """A song's vocabulary per bar, as :meth:`generate` chooses it: the song's plan from its bar music
        (``music.song_structure.analyse_song`` of ``bar_music``, the descriptors of the N bars; None: no
        structure) and ``direction`` (``song_plan``), the emission of every music term
        (:meth:`music_emissions`), then :meth:`choose_vocabularies`.

        Returns:
            (path (N,), plan, emission (N, K)).
        """
        structure = None
        if bar_music is not None:
            from ..music.song_structure import analyse_song

            structure = analyse_song(bar_music)
        plan = plan_song(structure, direction, np.shape(music_windows)[0])
        emission = self.music_emissions(music_windows, inside, plan)
        path = self.choose_vocabularies(music_windows, inside, bar_seconds, emission=emission, plan=plan)
        return path, plan, emission

    def choose_vocabularies(self, music_windows: np.ndarray, inside: np.ndarray | None = None,
                            bar_seconds: np.ndarray | None = None, *,
                            emission: np.ndarray | None = None, plan: SongPlan | None = None) -> np.ndarray:
        """The song's vocabulary per bar: (N,).

        Viterbi (eq. 13) over the music emission (eq. 11), among the vocabularies of
        :attr:`generated_vocabularies`, with a vocabulary used in the last
        ``no_repeat_bars`` bars costing ``repeat_cost`` nats (``hmm.varied_viterbi``).
        Given ``bar_seconds (N,)``, the song's tempo: if that path's mean speed (each
        chosen vocabulary's speed per bar over its bar's duration) is outside the band
        of :attr:`speed_target`, the emission is tilted towards livelier or calmer
        vocabularies until it is inside (``hmm.balanced_speed_path``; a model trained
        without any known tempo has no target).  ``emission (N, K)``: the log emission to decode
        with (default eq. 11 alone); ``plan``: the song's plan (bars that copy earlier ones, section
        groups whose moves differ; ``song_plan``).
        """
        tables = self.tables
        if emission is None:
            emission = self.music_emission(music_windows, inside)
        allowed = self.generated_vocabularies
        copy_of = None if plan is None else plan.copy_of
        groups = None if plan is None else plan.groups
        recall = None if plan is None else plan.recall
        distance = self.vocabulary_distance if recall is not None else None

        def decode(tilt):
            return hmm.varied_viterbi(tables.log_initial, tables.log_transition, emission + tilt,
                                      no_repeat=self.no_repeat_bars, repeat_cost=self.repeat_cost,
                                      horizon=self.viterbi_horizon, allowed=allowed, copy_of=copy_of,
                                      groups=groups, contrast_cost=CONTRAST_COST, recall=recall,
                                      state_distance=distance, recall_cost=RECALL_COST, copy_bonus=COPY_BONUS,
                                      prior_scale=self.unpaired_share)
        if bar_seconds is None or not self.speed_target[1] > 0:
            return decode(0.0)
        seconds = np.maximum(np.asarray(bar_seconds, dtype=float), 1e-6)
        log_speed = np.log(np.maximum(self.vocabulary_speed_per_bar, 1e-6))[None, :] - np.log(seconds)[:, None]
        path, _ = hmm.balanced_speed_path(decode, log_speed, float(self.speed_target[0]),
                                          float(self.speed_target[1]))
        return path

    def window_poses(self, vocab: int, t: np.ndarray, *, variation: float = 0.0,
                     rng: np.random.Generator | None = None) -> np.ndarray:
        """Poses of vocabulary ``vocab`` at normalised times ``t (T,)``: (T, 79), unit quaternions.

        The posterior mean, plus ``variation`` × (a draw of f − its mean) when ``variation``
        > 0 (``rng`` draws it): a smooth function from the posterior of f with the members'
        own spread as their noise (``GpClusters.variation_posterior``), never observation
        noise.
        """
        post = self.vocab.posteriors(self.grid_t)[int(vocab)]
        z = post.mean(t)
        if variation > 0.0 and t.size:
            wide = self.vocab.variation_posterior(self.grid_t, int(vocab))
            z = z + variation * (wide.sample(t, rng) - wide.mean(t))
        pose = self.pose_standardizer.inverse(z)
        pose[:, 3:] = quat.normalize(pose[:, 3:].reshape(-1, len(POSE_ROTATION_BONES), 4)).reshape(pose.shape[0], -1)
        return pose

    def generate(self, features, grid, duration: float, *, fps: float = 30.0, seed: int = 0,
                 variation: float = 0.0, beat_accent: float | None = None, bar_music=None,
                 direction: Direction = Direction(), rendering=None, progress: Progress | None = None,
                 timings: dict | None = None) -> GeneratedDance:
        """A dance for a song given its feature frames and beat grid.

        Args:
            features: ``audio.FeatureFrames`` of the song.
            grid: its ``beats.BeatGrid`` (seconds from the song's time 0).
            duration: the song's length in seconds.
            fps: output frame rate; frames are at i / fps, i = 0 .. floor(duration·fps).
            seed: seeds the posterior samples (used only when ``variation`` > 0).
            variation: ≥ 0; 0 gives the posterior mean (the same dance every run).
            beat_accent: α in [0, 1] of the beat accent warp (``beat_accent``: the motion slows
                on each beat and hurries between; 0 = off); None = :attr:`beat_accent`.
            bar_music: the song's ``music.bar_features.BarMusic`` over :func:`song_bars`, whose
                structure (``music.song_structure.analyse_song``: repeats, sections, intensity) the
                dance follows; None: no structure is followed (the paper's path).
            direction: what of the structure the dance follows (``song_plan.Direction``).
            rendering: a ``bar_rendering.BarRendering`` of the song's bars to render as it is (a
                directed dance's plan, ``dance_plan``) instead of decoding the music; None: decode.
            timings: if a dict, the seconds of each stage are added to it.

        Returns:
            :class:`GeneratedDance`.
        """
        if not (np.isfinite(variation) and variation >= 0.0):
            raise ValueError("variation must be a finite number >= 0")
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError("fps must be positive")
        accent = self.beat_accent if beat_accent is None else beat_accent_mod.check_beat_accent(beat_accent)
        with single_threaded_blas():
            return self._generate(features, grid, duration, fps=fps, seed=seed, variation=variation,
                                  accent=accent, bar_music=bar_music, direction=direction,
                                  rendering=rendering, progress=progress or _no_progress, lap=Laps(timings))

    def _generate(self, features, grid, duration, *, fps, seed, variation, accent, bar_music, direction,
                  rendering, progress, lap) -> GeneratedDance:
        from .windows import bar_durations, feature_windows, window_times

        bars = song_bars(grid, duration)
        progress(0.0, f"music windows of {bars.size} bars")
        music = feature_windows(features, grid, bars)
        sample_times = window_times(grid, bars)
        inside = (sample_times >= 0.0) & (sample_times <= duration)
        lap("music windows")
        if bar_music is not None and not np.array_equal(np.asarray(bar_music.bars), bars):
            raise ValueError("bar_music must describe the song's bars (generation.song_bars)")
        if rendering is None:
            path, plan, emission = self.decode(music, inside, bar_durations(grid, bars), bar_music=bar_music,
                                               direction=direction)
            mirrored, varied = plan.renderings(path)
            rendering = BarRendering.of_path(path, seed, mirrored, varied)
        else:                               # a plan's bars (``dance_plan``): rendered as they are
            if len(rendering) != bars.size:
                raise ValueError(f"the rendering has {len(rendering)} bars, the song {bars.size}")
            plan = None
            emission = None
            path = rendering.vocab
        lap("structure, emissions + viterbi")
        progress(0.4, "dance windows")
        num_frames = int(math.floor(duration * fps + 1e-9)) + 1
        times = np.arange(num_frames) / fps
        positions = frame_positions(grid, np.arange(num_frames), fps, accent)
        frames = blend.window_frames(positions, bars)
        poses = render_windows(self, rendering, np.arange(bars.size), frames, variation=variation)
        lap("GP means" if variation == 0 else "GP means + samples")
        progress(0.8, "cross-fading")
        pose = blend.blend_windows(num_frames, frames, poses)
        if not np.all(np.isfinite(pose)) or np.max(np.abs(pose[:, :3]), initial=0.0) > 1e6:
            where = f"{self.path}: " if self.path is not None else ""
            raise ModelFileError(f"{where}the model gives non-finite or absurd poses (its numbers are "
                                 f"damaged); retrain it (python -m machinedancing train) or use the bundled model")
        pose = pose.astype(np.float32)
        lap("blending")
        progress(1.0, "done")
        return GeneratedDance(pose=pose, times=times, fps=float(fps), grid=grid, bars=bars,
                              vocab=np.asarray(path, dtype=np.int64).copy(), duration=float(duration),
                              emission=emission, plan=plan, rendering=rendering, beat_accent=accent)

    # -- file
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The arrays of the model file (see :data:`ARRAY_SPEC`)."""
        return {
            "format": np.array(FORMAT_NAME),
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "metadata_json": np.array(json.dumps(self.metadata, ensure_ascii=False, default=_json_default)),
            "grid_t": self.grid_t.astype(np.float64),
            "pose_bones": np.array(POSE_BONES),
            "quat_reference": self.quat_reference.astype(np.float64),
            "pose_mean": self.pose_standardizer.mean.astype(np.float64),
            "pose_std": self.pose_standardizer.std.astype(np.float64),
            "music_mean": self.music_standardizer.mean.astype(np.float64),
            "music_std": self.music_standardizer.std.astype(np.float64),
            "vocab_theta": self.vocab.theta.astype(np.float64),
            "vocab_count": self.vocab.count.astype(np.int64),
            "vocab_mean_window": self.vocab.mean_window.astype(np.float32),
            "vocab_generated": (np.ones(self.n_vocab) if self.vocab.generated is None
                                else np.asarray(self.vocab.generated)).astype(np.int64),
            "vocab_spread": (np.zeros(self.n_vocab) if self.vocab.spread is None
                             else np.asarray(self.vocab.spread)).astype(np.float64),
            "music_theta": self.music.theta.astype(np.float64),
            "music_count": self.music.count.astype(np.int64),
            "music_mean_window": self.music.mean_window.astype(np.float32),
            "occurrence_counts": self.counts.occurrence.astype(np.float64),
            "transition_counts": self.counts.transition.astype(np.float64),
            "cooccurrence_counts": self.counts.cooccurrence.astype(np.float64),
            "smoothing": self.smoothing.astype(np.float64),
            "speed_target": self.speed_target.astype(np.float64),
        }

    def save(self, path) -> None:
        """Write the model to ``path`` (a ``.npz``) atomically."""
        savez_atomic(path, self.to_arrays(), compress=True)


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ----------------------------------------------------------------------------- loading
