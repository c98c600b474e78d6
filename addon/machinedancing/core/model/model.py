# SPDX-License-Identifier: GPL-3.0-or-later
"""The MachineDancing model: fitting from windows, generating a dance, the model file.

What a model holds (everything generation needs, nothing per training window):

- the shared window grid ``GRID_T (S,)``;
- the dance vocabularies v (K): per vocabulary θ = (log σ², log λ, log a²), the window
  count M and the mean window ȳ (S, 79) of its standardised windows: the GP
  posterior depends on the data only through (M, ȳ) (``gp.GridPosterior``);
- the music clusters z (Kz): the same for standardised (S, 32) feature windows;
- the HMM counts (occurrences, transitions, co-occurrences of v and z) and the
  additive smoothing that turns them into tables (``hmm``);
- the standardisation of poses and of music features, and the quaternion
  reference hemispheres (below);
- metadata: format version, feature and window settings, K, Kz, the training
  summary, the training data's terms.

Standardisation.  Quaternion signs are made consistent first: per bone a
reference quaternion r (the principal eigenvector of Σ q qᵀ over all training
samples, w ≥ 0); each window's track of that bone is made sign-continuous
along the window and then flipped as a whole if Σ_s q_s·r < 0.  So signs agree
across windows and dances, and a window with a turn through 180° stays
continuous.  Then each of the 79 (and 32) dimensions is shifted by its mean and
divided by its standard deviation over all training samples (floored, so a
bone that hardly moves is not blown up to unit variance).  The GPs (zero mean,
unit amplitude) work on these numbers; generation de-standardises and
renormalises the quaternions.

Generation (paper §2.5).  Per bar of the new song the music window is scored
by every music cluster (its GP predictive density), mixed by P(z|v) (eq. 11),
Viterbi picks the vocabulary sequence (eq. 13), and each window's motion is its
vocabulary's posterior mean at the song's own frame times (frames mapped into
the window's normalised time by that bar's beats), plus ``variation`` × (a
seeded posterior sample − the mean).  :mod:`.blend` cross-fades the windows.

File: one ``.npz`` (see :data:`ARRAY_SPEC`), written atomically, read with
``allow_pickle=False``; :func:`load_model` checks the version and every shape
and raises :class:`~.errors.ModelFileError` saying what is wrong.
"""
from __future__ import annotations

import json
import math
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from . import beat_accent as beat_accent_mod, blend, hmm
from ..motion import quat
from ..errors import ModelFileError, TrainingDataError
from ..fileio import atomic_output
from ..motion.skeleton import POSE_BONES, POSE_DIM, POSE_ROTATION_BONES, pose_rotation_slice

__all__ = [
    "FORMAT_NAME", "FORMAT_VERSION", "DATA_TERMS_UNKNOWN", "Standardizer", "GpClusters",
    "TrainingDance", "GeneratedDance", "Model", "fit_model", "load_model",
    "quaternion_reference", "align_pose_windows", "song_bars",
]

FORMAT_NAME = "machinedancing-model"
#: 2: bounded noise, vocabularies split until they move, the speed target (``speed_target``)
#: and the generation settings in the metadata; 1: the first format (no longer read).
FORMAT_VERSION = 2

#: Floors of the per-dimension standard deviation: centre position (MMD units,
#: 0.1 ≈ 8 mm), quaternion components (0.01 ≈ 1.1° of rotation), music features
#: (MFCC units).  Below these a dimension's spread is jitter, not motion.
STD_FLOOR_POSITION = 0.1
STD_FLOOR_QUATERNION = 0.01
STD_FLOOR_MUSIC = 1e-3

MUSIC_DIM = 32
#: Two training windows this close (mean squared difference per standardised element)
#: are one window danced twice: choreography copied and pasted in the editor.  The
#: vocabularies see it once (a vocabulary of two copies would generate a copy); the
#: HMM still counts every bar.
DUPLICATE_MSE = 0.03
#: Generation never uses a vocabulary of fewer unique windows than this: a
#: vocabulary of one window generates (almost) that window, a copy.
MIN_GENERATED_MEMBERS = 2
#: A vocabulary of at most this many windows whose mean is a copy of one of them (two
#: near-identical windows, say) is not generated; in a larger one the mean passing close
#: to one member is a move several windows agree on.
COPY_CHECK_MAX_MEMBERS = 3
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
#: Generation keeps the dance's mean upper-body speed within this factor (in log) of the
#: training windows' mean speed, at the song's own tempo (``hmm.balanced_speed_path``).
SPEED_TOLERANCE = math.log(1.2)
#: Music standardisation blocks: MFCC 1..16 and ΔMFCC 1..16 each share one spread.
MUSIC_BLOCKS = (slice(0, 16), slice(16, 32))
#: How music feature windows are standardised before the music GPs see them:
#: "song-mean" (the default) — minus the song's own per-dimension means (cepstral
#: mean normalisation: a louder or differently mastered copy of a song gets the
#: same dance), divided by the training set's per-block spreads; "song" — the
#: song's own means and spreads; "global" — the training set's means and spreads
#: (the paper's literal choice).  On the bundled data "song-mean" and "global"
#: score the same held out; "global" changes the dance when the same song is
#: played 10 dB quieter, and "song" freezes on one vocabulary for songs unlike
#: the training song (figures in the report of the model work).
MUSIC_NORMALISATIONS = ("song-mean", "song", "global")

#: Used when the training data's terms are not known (a folder of dances).
DATA_TERMS_UNKNOWN = ("The terms of the training data were not recorded: check the licences of the "
                      "dances and songs this model was trained from before sharing it or its output.")

Progress = Callable[[float, str], None]


def _no_progress(fraction: float, message: str) -> None:
    return None


def _sub_progress(progress: Progress, lo: float, hi: float) -> Progress:
    return lambda f, m: progress(lo + (hi - lo) * min(max(float(f), 0.0), 1.0), m)


# ----------------------------------------------------------------------------- standardisation

@dataclass(frozen=True)
class Standardizer:
    """Per-dimension affine map to zero mean, unit spread: ``z = (x - mean) / std``.

    Attributes: ``mean (d,)``, ``std (d,)`` (> 0).
    """

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, samples: np.ndarray, floor: np.ndarray | float) -> "Standardizer":
        """From samples ``(..., d)`` (all leading axes pooled); std floored at ``floor`` ((d,) or scalar)."""
        x = np.asarray(samples, dtype=float).reshape(-1, np.shape(samples)[-1])
        return cls(x.mean(axis=0), np.maximum(x.std(axis=0), floor))

    @classmethod
    def fit_blocks(cls, samples: np.ndarray, blocks: Sequence[slice], floor: float) -> "Standardizer":
        """Per-dimension means, one spread per block of dimensions (the RMS of its dimensions' stds).

        Keeps the relative sizes of the dimensions inside a block (for MFCCs: the
        low coefficients, which carry timbre, are not drowned by the near-constant
        high ones).
        """
        x = np.asarray(samples, dtype=float).reshape(-1, np.shape(samples)[-1])
        std = x.std(axis=0)
        out = np.empty_like(std)
        for b in blocks:
            out[b] = max(float(np.sqrt(np.mean(std[b] ** 2))), floor)
        return cls(x.mean(axis=0), out)

    def transform(self, x: np.ndarray) -> np.ndarray:
        """``(..., d)`` -> standardised ``(..., d)``."""
        return (np.asarray(x, dtype=float) - self.mean) / self.std

    def inverse(self, z: np.ndarray) -> np.ndarray:
        """Standardised ``(..., d)`` -> original units ``(..., d)``."""
        return np.asarray(z, dtype=float) * self.std + self.mean


def pose_std_floor() -> np.ndarray:
    """(79,) the standard-deviation floors of the pose dimensions."""
    floor = np.full(POSE_DIM, STD_FLOOR_QUATERNION)
    floor[:3] = STD_FLOOR_POSITION
    return floor


def normalise_music(music_windows: np.ndarray, training: Standardizer, mode: str,
                    inside: np.ndarray | None = None) -> np.ndarray:
    """Standardised music windows (N, S, 32) of one song (see :data:`MUSIC_NORMALISATIONS`).

    Args:
        music_windows: (N, S, 32) raw feature windows of one song.
        training: the pooled training standardisation (per-dimension mean, per-block std).
        mode: "song", "song-mean" or "global".
        inside: (N, S) bool, the samples inside the song (the song's statistics use
            only those); None = all.
    """
    x = np.asarray(music_windows, dtype=float)
    if mode == "global" or x.shape[0] == 0:
        return training.transform(x)
    samples = x[inside] if inside is not None and np.any(inside) else x.reshape(-1, x.shape[-1])
    own = Standardizer.fit_blocks(samples, MUSIC_BLOCKS, STD_FLOOR_MUSIC)
    if mode == "song-mean":
        own = Standardizer(own.mean, training.std)
    return own.transform(x)


def quaternion_reference(pose_samples: np.ndarray) -> np.ndarray:
    """Per bone, the sign-free mean rotation of training samples: (19, 4), w ≥ 0.

    Args:
        pose_samples: (..., 79) poses (leading axes pooled).

    The principal eigenvector of Σ q qᵀ (invariant to each sample's sign).
    """
    x = np.asarray(pose_samples, dtype=float).reshape(-1, POSE_DIM)
    ref = np.empty((len(POSE_ROTATION_BONES), 4))
    for k in range(len(POSE_ROTATION_BONES)):
        q = quat.normalize(x[:, pose_rotation_slice(k)])
        w, u = np.linalg.eigh(q.T @ q)
        r = u[:, -1]
        pivot = 3 if abs(r[3]) > 1e-6 else int(np.argmax(np.abs(r)))
        ref[k] = r if r[pivot] >= 0 else -r
    return ref


def align_pose_windows(pose_windows: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Consistent quaternion signs: continuous along each window, its hemisphere that of ``reference``.

    Args:
        pose_windows: (N, S, 79) windows of poses (or (S, 79) for one window).
        reference: (19, 4) per-bone reference quaternions.

    Returns:
        The same shape, unit quaternions.
    """
    w = np.array(pose_windows, dtype=float)
    single = w.ndim == 2
    if single:
        w = w[None]
    for k in range(len(POSE_ROTATION_BONES)):
        cols = pose_rotation_slice(k)
        q = quat.make_continuous(quat.normalize(w[:, :, cols]), axis=1)     # (N, S, 4)
        side = np.sum(q @ reference[k], axis=1)                            # (N,)
        w[:, :, cols] = np.where(side[:, None, None] < 0, -q, q)
    return w[0] if single else w


# ----------------------------------------------------------------------------- GP clusters

@dataclass
class GpClusters:
    """K GP clusters on the shared grid, by their sufficient statistics.

    Attributes:
        theta: (K, 3) float64 (log σ², log λ, log a²).
        count: (K,) int64 windows per cluster (≥ 1).
        mean_window: (K, S, d) mean standardised window ȳ.
        generated: (K,) bool, the vocabularies generation may use (dance vocabularies:
            :func:`copy_free_vocabularies`); None for music clusters.
        spread: (K,) the members' variance about their mean per element (unbiased; 0 for
            one member): how much the windows of a vocabulary differ.  None: unknown (0).
    """

    theta: np.ndarray
    count: np.ndarray
    mean_window: np.ndarray
    generated: np.ndarray | None = None
    spread: np.ndarray | None = None
    _posteriors: list | None = field(default=None, repr=False, compare=False)
    _variation_posteriors: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def num_clusters(self) -> int:
        return int(self.count.shape[0])

    @property
    def num_dims(self) -> int:
        return int(self.mean_window.shape[2])

    def posteriors(self, grid_t: np.ndarray) -> list:
        """One ``gp.GridPosterior`` per cluster (built once)."""
        if self._posteriors is None:
            from .gp import GridPosterior
            self._posteriors = [GridPosterior(grid_t, self.mean_window[k].astype(float), int(self.count[k]),
                                              self.theta[k]) for k in range(self.num_clusters)]
        return self._posteriors

    def variation_posterior(self, grid_t: np.ndarray, k: int):
        """The posterior of cluster ``k``'s f for drawing variations: the members' own spread
        (:attr:`spread`) as their noise where it exceeds the fitted σ², so a draw differs
        from the mean as much as the members' disagreement leaves f uncertain (σ²/M),
        not as little as the noise bound says."""
        k = int(k)
        if k not in self._variation_posteriors:
            from .gp import GridPosterior
            theta = self.theta[k].copy()
            if self.spread is not None:
                theta[0] = max(theta[0], math.log(max(float(self.spread[k]), 1e-12)))
            self._variation_posteriors[k] = GridPosterior(grid_t, self.mean_window[k].astype(float),
                                                          int(self.count[k]), theta)
        return self._variation_posteriors[k]

    def log_predictive(self, grid_t: np.ndarray, windows: np.ndarray) -> np.ndarray:
        """Predictive log density of standardised windows ``(N, S, d)`` under each cluster: (N, K)."""
        from .gp import log_predictive_many, window_grams

        posts = self.posteriors(grid_t)
        if windows.shape[0] == 0:
            return np.zeros((0, self.num_clusters))
        windows = np.asarray(windows, dtype=float)
        return log_predictive_many(posts, windows, window_grams(windows))


def _clusters_from_vocabulary(vocabulary, windows: np.ndarray, grid_t: np.ndarray
                              ) -> tuple[GpClusters, np.ndarray]:
    """Non-empty clusters of a fitted ``vocabulary.Vocabulary``, relabelled 0..K-1.

    Returns the clusters and the (N,) labels of ``windows`` in the new numbering.
    The sufficient statistics are recomputed from the windows (shifted as the
    vocabulary registered them) and the labels, so they match the labels exactly.
    """
    labels = np.asarray(vocabulary.labels, dtype=np.int64)
    if getattr(vocabulary, "shifts", None) is not None:          # registered members (vocabulary_energy)
        from .vocabulary_energy import shift_windows
        windows = shift_windows(windows, vocabulary.shifts)
    thetas = np.asarray(_vocab_thetas(vocabulary), dtype=float)
    used = np.unique(labels)
    new = np.full(max(int(labels.max()) + 1, thetas.shape[0]), -1, dtype=np.int64)
    new[used] = np.arange(used.size)
    counts = np.array([np.sum(labels == u) for u in used], dtype=np.int64)
    means = np.stack([windows[labels == u].mean(axis=0) for u in used])
    spread = np.array([np.mean((windows[labels == u] - m) ** 2) * c / max(c - 1, 1)
                       for u, m, c in zip(used, means, counts)])
    return GpClusters(thetas[used], counts, means, spread=spread), new[labels]


def _vocab_thetas(vocabulary) -> np.ndarray:
    return np.asarray(vocabulary.thetas)


# ----------------------------------------------------------------------------- training

@dataclass
class TrainingDance:
    """One dance's windows, ready for fitting.

    Attributes:
        name: for the summary.
        bars: (N,) int bar numbers of the windows (transitions are counted between
            consecutive bar numbers only).
        pose_windows: (N, S, 79) raw poses on the window grid (MMD units, quaternions).
        music_windows: (N, S, 32) raw feature windows, or None for a dance without audio.
        info: free-form facts for the training summary (grid source, tempo, ...).
        bar_seconds: (N,) duration of each window's bar in seconds (for the speed prior), or
            None to take it from ``info["tempo_bpm"]`` (4/4), or to leave the dance out of it.
    """

    name: str
    bars: np.ndarray
    pose_windows: np.ndarray
    music_windows: np.ndarray | None = None
    info: dict = field(default_factory=dict)
    bar_seconds: np.ndarray | None = None

    def window_bar_seconds(self) -> np.ndarray | None:
        """(N,) seconds per bar of the windows, or None when unknown."""
        if self.bar_seconds is not None:
            return np.asarray(self.bar_seconds, dtype=float)
        bpm = self.info.get("tempo_bpm") if self.info else None
        if bpm:
            return np.full(self.pose_windows.shape[0], 240.0 / float(bpm))
        return None


def fit_model(dances: Sequence[TrainingDance], grid_t: np.ndarray, *, n_vocab: int | None = None,
              n_music: int | None = None, seed: int = 0, progress: Progress | None = None,
              data_terms: str = DATA_TERMS_UNKNOWN, feature_settings: dict | None = None,
              extra_summary: dict | None = None, music_normalisation: str = "song-mean",
              min_energy_kept: float | None = None) -> "Model":
    """Fit vocabularies, music clusters and the HMM from training windows.

    Args:
        dances: the training dances; at least one with ≥ 2 windows, and at least
            one with music for the music side.
        grid_t: (S,) the shared window grid.
        n_vocab, n_music: K and Kz, or None to let ``vocabulary.fit_vocabulary`` choose.
            ``n_vocab`` is the K hard EM starts from: vocabularies whose mean keeps
            less than ``min_energy_kept`` of their members' energy are then split.
        seed: seeds the clusterings' initialisation (same seed, same model).
        progress: ``progress(fraction, message)``.
        min_energy_kept: None = ``vocabulary_energy.MIN_ENERGY_KEPT``; 0 splits nothing.

    Raises:
        TrainingDataError: no windows, or no dance with music.
    """
    from .vocabulary import fit_vocabulary

    progress = progress or _no_progress
    t0 = time.perf_counter()
    grid_t = np.asarray(grid_t, dtype=float)
    dances = [d for d in dances if d.pose_windows.shape[0] > 0]
    if not dances or sum(d.pose_windows.shape[0] for d in dances) < 2:
        raise TrainingDataError("no usable dance: fewer than two whole bars of motion in the training data; "
                                "give dances at least a few bars long")
    with_music = [d for d in dances if d.music_windows is not None and d.music_windows.shape[0] > 0]
    if not with_music:
        raise TrainingDataError("no dance has usable music (audio covering at least one whole window): "
                                "the model needs at least one dance paired with its song")
    poses = np.concatenate([d.pose_windows for d in dances]).astype(float)
    reference = quaternion_reference(poses)
    aligned = align_pose_windows(poses, reference)
    pose_std = Standardizer.fit(aligned, pose_std_floor())
    dance_z = pose_std.transform(aligned)
    if music_normalisation not in MUSIC_NORMALISATIONS:
        raise ValueError(f"music_normalisation must be one of {MUSIC_NORMALISATIONS}")
    music = np.concatenate([d.music_windows for d in with_music]).astype(float)
    music_std = Standardizer.fit_blocks(music, MUSIC_BLOCKS, STD_FLOOR_MUSIC)
    music_z = np.concatenate([normalise_music(d.music_windows, music_std, music_normalisation)
                              for d in with_music])

    from .gp import NOISE_VAR_MAX, NOISE_VAR_MIN
    from .vocabulary_energy import MIN_ENERGY_KEPT

    min_kept = MIN_ENERGY_KEPT if min_energy_kept is None else float(min_energy_kept)
    original = first_copies(dance_z, DUPLICATE_MSE)
    unique = np.flatnonzero(original == np.arange(original.size))
    progress(0.0, f"dance vocabulary: clustering {unique.size} windows "
                  f"({original.size - unique.size} copies of others set aside)")
    k_start = None if n_vocab is None else min(int(n_vocab), unique.size)
    vocab_fit = fit_vocabulary(dance_z[unique], grid_t, n_clusters=k_start, seed=seed,
                               progress=_sub_progress(progress, 0.0, 0.75),
                               min_energy_kept=min_kept if min_kept > 0 else None)
    vocab, unique_labels = _clusters_from_vocabulary(vocab_fit, dance_z[unique], grid_t)
    position = np.full(original.size, -1, dtype=np.int64)
    position[unique] = np.arange(unique.size)
    vocab_labels = unique_labels[position[original]]           # a copy takes its original's label
    mean_log_speed = training_mean_log_speed(dances, grid_t)
    speed_target = (np.array([0.0, 0.0]) if mean_log_speed is None          # no tempo known: no target
                    else np.array([mean_log_speed, SPEED_TOLERANCE]))
    progress(0.75, f"music clusters: clustering {music_z.shape[0]} windows")
    music_fit = fit_vocabulary(music_z, grid_t, n_clusters=n_music, seed=seed,
                               progress=_sub_progress(progress, 0.75, 0.97))
    music_clusters, music_labels = _clusters_from_vocabulary(music_fit, music_z, grid_t)

    # per-dance label sequences, split at gaps in the bar numbers
    vocab_seqs, music_seqs = [], []
    per_dance_vocab, per_dance_music = [], []
    start_v = start_m = 0
    for d in dances:
        n = d.pose_windows.shape[0]
        v = vocab_labels[start_v:start_v + n]
        start_v += n
        z = None
        if any(d is w for w in with_music):
            z = music_labels[start_m:start_m + n]
            start_m += n
        per_dance_vocab.append(v)
        per_dance_music.append(z)
        cuts = np.flatnonzero(np.diff(np.asarray(d.bars)) != 1) + 1
        for piece in np.split(np.arange(n), cuts):
            vocab_seqs.append(v[piece])
            music_seqs.append(None if z is None else z[piece])
    counts = hmm.count_sequences(vocab_seqs, music_seqs, vocab.num_clusters, music_clusters.num_clusters)
    smoothing = np.array([hmm.SMOOTHING_INITIAL, hmm.SMOOTHING_TRANSITION, hmm.SMOOTHING_MUSIC])

    vocab_ll = float(np.sum(vocab.log_predictive(grid_t, dance_z)[np.arange(dance_z.shape[0]), vocab_labels]))
    summary = {
        "dances": [dict({"name": d.name, "windows": int(d.pose_windows.shape[0]),
                         "music_windows": int(0 if d.music_windows is None else d.music_windows.shape[0])},
                        **d.info) for d in dances],
        "windows": int(dance_z.shape[0]),
        "music_windows": int(music_z.shape[0]),
        "vocabulary_sizes": vocab.count.tolist(),
        "music_cluster_sizes": music_clusters.count.tolist(),
        "seed": int(seed),
        "n_vocab_requested": n_vocab,
        "duplicate_windows": int(original.size - unique.size),
        "energy_splits": int(vocab_fit.energy_splits),
        "mean_speed_units_per_second": None if mean_log_speed is None else round(math.exp(mean_log_speed), 3),
        "n_music_requested": n_music,
        "training_log_predictive_per_window": vocab_ll / dance_z.shape[0],
        "training_seconds": round(time.perf_counter() - t0, 2),
    }
    if extra_summary:
        summary.update(extra_summary)
    metadata = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "n_vocab": vocab.num_clusters,
        "n_music": music_clusters.num_clusters,
        "features": feature_settings if feature_settings is not None else _current_feature_settings(),
        "window": {"grid_size": int(grid_t.size), "start": -0.5, "end": 1.0,
                   "unit": "bar (4/4); the window of bar n spans beat 3 of bar n-1 to the end of bar n"},
        "skeleton": "MMD standard (Ver2): センター position + 19 local rotations (skeleton.POSE_BONES)",
        "standardisation": {
            "quaternions": "per-bone reference hemisphere (principal eigenvector), each window "
                           "sign-continuous and flipped as a whole to it",
            "std_floor_position": STD_FLOOR_POSITION, "std_floor_quaternion": STD_FLOOR_QUATERNION,
            "std_floor_music": STD_FLOOR_MUSIC},
        "smoothing": {"initial": smoothing[0], "transition": smoothing[1], "music_given_vocab": smoothing[2]},
        "music_normalisation": music_normalisation,
        "vocabularies": {"noise_var_bounds": [NOISE_VAR_MIN, NOISE_VAR_MAX],
                         "min_energy_kept": min_kept, "duplicate_mse": DUPLICATE_MSE},
        "generation": {"min_members": MIN_GENERATED_MEMBERS, "no_repeat_bars": NO_REPEAT_BARS,
                       "repeat_cost": REPEAT_COST, "horizon_bars": VITERBI_HORIZON},
        "training": summary,
        "data_terms": data_terms,
    }
    progress(1.0, f"model: {vocab.num_clusters} vocabularies, {music_clusters.num_clusters} music clusters")
    model = Model(grid_t=grid_t, vocab=vocab, music=music_clusters, counts=counts, smoothing=smoothing,
                  quat_reference=reference, pose_standardizer=pose_std, music_standardizer=music_std,
                  metadata=metadata, speed_target=speed_target)
    model.training_labels = TrainingLabels(tuple(d.name for d in dances), tuple(per_dance_vocab),
                                           tuple(per_dance_music))
    model.vocab.generated = copy_free_vocabularies(model, poses[unique], unique_labels)
    summary["generated_vocabularies"] = int(np.count_nonzero(model.vocab.generated))
    return model


def copy_free_vocabularies(model: "Model", member_windows: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(K,) bool: the vocabularies generation may use.

    A vocabulary needs at least ``MIN_GENERATED_MEMBERS`` windows, and the mean window
    (the posterior mean, in poses) of a small one (at most ``COPY_CHECK_MAX_MEMBERS``)
    must not be a copy of one of its members: its joints
    (centred as :func:`.metrics.window_distances` does) at least
    :data:`.metrics.COPY_DISTANCE` from every member's, over the whole window and over
    the part no neighbour blends into (``blend.SOLO_SPAN``).  ``member_windows (N, S, 79)``
    are the raw training windows the vocabularies were fitted on, ``labels (N,)`` theirs.
    """
    from ..evaluation.metrics import COPY_DISTANCE, pose_body_joints, window_distances

    out = model.vocab.count >= MIN_GENERATED_MEMBERS
    solo = blend.solo_mask(model.grid_t)
    for k in np.flatnonzero(out & (model.vocab.count <= COPY_CHECK_MAX_MEMBERS)):
        mean = pose_body_joints(model.window_poses(int(k), model.grid_t)[None])
        members = pose_body_joints(member_windows[labels == k])
        nearest = min(window_distances(mean, members).min(),          # the whole window, and the
                      window_distances(mean[:, solo], members[:, solo]).min())   # part played alone
        out[k] = bool(nearest >= COPY_DISTANCE)
    return out


def first_copies(windows: np.ndarray, tol: float) -> np.ndarray:
    """For each of ``windows (N, S, d)``, the first window it copies: (N,) int.

    Window j copies an earlier window i when their mean squared difference per
    element is below ``tol``; a window that copies nothing earlier maps to itself.
    """
    x = np.asarray(windows, dtype=float).reshape(np.shape(windows)[0], -1)
    n, size = x.shape
    sq = np.einsum("nf,nf->n", x, x)
    out = np.arange(n)
    for start in range(0, n, 256):                    # (256, N) blocks of the distance matrix
        rows = slice(start, min(n, start + 256))
        dist = (sq[rows, None] + sq[None, :] - 2.0 * x[rows] @ x.T) / size
        for r, i in enumerate(range(rows.start, rows.stop)):
            earlier = np.flatnonzero(dist[r, :i] < tol)
            if earlier.size:
                out[i] = out[earlier[0]]
    return out


def training_mean_log_speed(dances: Sequence[TrainingDance], grid_t: np.ndarray) -> float | None:
    """log of the training windows' mean upper-body speed in units per second.

    Each window's speed in units per bar (``energy.window_speed_per_bar``) over its bar's
    duration; dances whose tempo is unknown are left out (all unknown: None).
    """
    from .energy import window_speed_per_bar

    step = float(np.median(np.diff(grid_t)))
    speeds = []
    for d in dances:
        seconds = d.window_bar_seconds()
        if seconds is None or d.pose_windows.shape[0] == 0:
            continue
        speeds.append(window_speed_per_bar(d.pose_windows, step) / np.maximum(seconds, 1e-6))
    if not speeds:
        return None
    return math.log(max(float(np.mean(np.concatenate(speeds))), 1e-3))


@dataclass(frozen=True)
class TrainingLabels:
    """The labels hard EM gave the training windows (kept on a freshly fitted model, not saved).

    ``names`` per dance; ``vocab`` per dance (N_i,) int; ``music`` per dance (N_i,) int or None.
    """

    names: tuple
    vocab: tuple
    music: tuple


def _current_feature_settings() -> dict:
    from ..music import audio
    return {"sample_rate": audio.SAMPLE_RATE, "n_fft": audio.N_FFT, "hop_length": audio.HOP_LENGTH,
            "n_mels": audio.N_MELS, "n_mfcc": audio.N_MFCC, "feature_dim": audio.FEATURE_DIM,
            "delta": "first difference of consecutive MFCC frames"}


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
    """

    pose: np.ndarray
    times: np.ndarray
    fps: float
    grid: object
    bars: np.ndarray
    vocab: np.ndarray
    duration: float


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
#: Largest model file member we agree to read (bytes), so a tampered header cannot
#: make us allocate gigabytes.
_MAX_MEMBER_BYTES = 256 * 1024 * 1024
#: Largest |value| a stored mean window of standardised data may hold.
_MAX_STANDARDISED = 1e6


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

    def choose_vocabularies(self, music_windows: np.ndarray, inside: np.ndarray | None = None,
                            bar_seconds: np.ndarray | None = None) -> np.ndarray:
        """The song's vocabulary per bar: (N,).

        Viterbi (eq. 13) over the music emission (eq. 11), among the vocabularies of
        :attr:`generated_vocabularies`, with a vocabulary used in the last
        ``no_repeat_bars`` bars costing ``repeat_cost`` nats (``hmm.varied_viterbi``).
        Given ``bar_seconds (N,)``, the song's tempo: if that path's mean speed (each
        chosen vocabulary's speed per bar over its bar's duration) is outside the band
        of :attr:`speed_target`, the emission is tilted towards livelier or calmer
        vocabularies until it is inside (``hmm.balanced_speed_path``; a model trained
        without any known tempo has no target).
        """
        tables = self.tables
        emission = hmm.music_emission(self.music_log_likelihood(music_windows, inside),
                                      tables.log_music_given_vocab)
        allowed = self.generated_vocabularies

        def decode(tilt):
            return hmm.varied_viterbi(tables.log_initial, tables.log_transition, emission + tilt,
                                      no_repeat=self.no_repeat_bars, repeat_cost=self.repeat_cost,
                                      horizon=self.viterbi_horizon, allowed=allowed)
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
                 variation: float = 0.0, beat_accent: float | None = None, progress: Progress | None = None,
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
                                  accent=accent, progress=progress or _no_progress, lap=Laps(timings))

    def _generate(self, features, grid, duration, *, fps, seed, variation, accent, progress, lap) -> GeneratedDance:
        from .windows import bar_durations, feature_windows, window_times

        bars = song_bars(grid, duration)
        progress(0.0, f"music windows of {bars.size} bars")
        music = feature_windows(features, grid, bars)
        sample_times = window_times(grid, bars)
        inside = (sample_times >= 0.0) & (sample_times <= duration)
        lap("music windows")
        bar_seconds = bar_durations(grid, bars)
        path = self.choose_vocabularies(music, inside, bar_seconds)
        lap("emissions + viterbi")
        progress(0.4, "dance windows")
        num_frames = int(math.floor(duration * fps + 1e-9)) + 1
        times = np.arange(num_frames) / fps
        positions = beat_accent_mod.accented_positions(grid, times, accent)
        frames = blend.window_frames(positions, bars)
        rng = np.random.default_rng(seed)
        poses = [self.window_poses(v, t, variation=variation, rng=rng) for v, (_, t) in zip(path, frames)]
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
                              vocab=path, duration=float(duration))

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
        arrays = self.to_arrays()
        with atomic_output(path, suffix=".npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)

    @classmethod
    def load(cls, path) -> "Model":
        return load_model(path)


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ----------------------------------------------------------------------------- loading

def _fail(path, what: str) -> ModelFileError:
    return ModelFileError(f"{path}: {what}; retrain it (python -m machinedancing train) "
                          f"or use the bundled model")


def _check_members(path: Path) -> None:
    """Check every .npy header's size against the bytes in the archive before reading."""
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    raise _fail(path, f"unexpected member {info.filename!r}: not a MachineDancing model file")
                if info.file_size > _MAX_MEMBER_BYTES:
                    raise _fail(path, f"member {info.filename!r} is implausibly large ({info.file_size} bytes)")
                with zf.open(info) as f:
                    version = np.lib.format.read_magic(f)
                    if version == (1, 0):
                        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                    elif version == (2, 0):
                        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
                    else:
                        raise _fail(path, f"member {info.filename!r} has an unknown array format {version}")
                    if dtype.hasobject:
                        raise _fail(path, f"member {info.filename!r} holds Python objects (not allowed)")
                    need = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
                    if need > info.file_size:
                        raise _fail(path, f"array {info.filename[:-4]!r} claims shape {shape} but the file "
                                          f"holds fewer bytes (truncated or tampered)")
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise ModelFileError(f"{path}: no such model file; give a model trained with "
                                 f"`python -m machinedancing train` (or omit -m for the bundled one)") from None
        raise _fail(path, f"not a MachineDancing model file ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'})") from None


def load_model(path) -> Model:
    """Read and check a model file.

    Raises:
        ModelFileError: not a model, another format version, a missing array, a
            wrong dtype or shape, non-finite numbers, inconsistent counts.
    """
    from .windows import GRID_T

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file; give a model trained with "
                             f"`python -m machinedancing train` (or omit -m for the bundled one)")
    _check_members(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise _fail(path, f"not a readable model file ({str(exc).splitlines()[0] if str(exc) else exc})") from None
    if "format" not in arrays or arrays["format"].shape != () or str(arrays["format"]) != FORMAT_NAME:
        raise _fail(path, "not a MachineDancing model file (no 'format' marker)")
    version = arrays.get("format_version")
    if version is None or version.shape != () or version.dtype.kind not in "iu":
        raise _fail(path, "the format version is missing")
    if int(version) != FORMAT_VERSION:
        raise ModelFileError(f"{path}: model file format version {int(version)}, but this add-on reads "
                             f"version {FORMAT_VERSION}; retrain the model with this add-on "
                             f"(python -m machinedancing train) or use the bundled model")
    dims = {"S": GRID_T.size, "D": POSE_DIM, "Dm": MUSIC_DIM, "B": len(POSE_BONES), "R": len(POSE_ROTATION_BONES)}
    if "vocab_count" in arrays and arrays["vocab_count"].ndim == 1:
        dims["K"] = arrays["vocab_count"].shape[0]
    if "music_count" in arrays and arrays["music_count"].ndim == 1:
        dims["Kz"] = arrays["music_count"].shape[0]
    for name, (kind, shape) in ARRAY_SPEC.items():
        if name not in arrays:
            raise _fail(path, f"the array {name!r} is missing")
        a = arrays[name]
        ok_kind = a.dtype.kind in ("iu" if kind == "i" else kind)
        if not ok_kind:
            raise _fail(path, f"the array {name!r} has dtype {a.dtype}, expected "
                              f"{ {'f': 'float', 'i': 'integer', 'U': 'text'}[kind] }")
        expected = tuple(dims.get(s, -1) if isinstance(s, str) else s for s in shape)
        if a.shape != expected:
            shown = "(" + ", ".join(f"{s}={dims.get(s, '?')}" if isinstance(s, str) else str(s) for s in shape) + ")"
            raise _fail(path, f"the array {name!r} has shape {a.shape}, expected {shown}")
        if kind == "f" and not np.all(np.isfinite(a)):
            raise _fail(path, f"the array {name!r} holds non-finite numbers")
    if dims.get("K", 0) < 1 or dims.get("Kz", 0) < 1:
        raise _fail(path, "the model has no vocabulary or no music cluster")
    if not np.allclose(arrays["grid_t"], GRID_T, rtol=0, atol=1e-9):
        raise _fail(path, "its window grid differs from this add-on's (windows.GRID_T)")
    if tuple(str(b) for b in arrays["pose_bones"]) != tuple(POSE_BONES):
        raise _fail(path, "its pose layout (bones) differs from this add-on's skeleton")
    for name in ("pose_std", "music_std"):
        if np.any(arrays[name] <= 0):
            raise _fail(path, f"{name} must be positive")
    from .gp import THETA_BOUNDS
    lo, hi = np.array(THETA_BOUNDS).T
    for name in ("vocab_theta", "music_theta"):
        if np.any(arrays[name] < lo - 1e-9) or np.any(arrays[name] > hi + 1e-9):
            raise _fail(path, f"the GP hyperparameters {name!r} lie outside the bounds every fit keeps "
                              f"(gp.THETA_BOUNDS)")
    for name in ("vocab_mean_window", "music_mean_window"):
        # standardised data: training means are a few units; far beyond is damage, and would
        # overflow when de-standardised
        if np.any(np.abs(arrays[name]) > _MAX_STANDARDISED):
            raise _fail(path, f"the array {name!r} holds implausibly large standardised values")
    for name in ("vocab_count", "music_count"):
        if np.any(arrays[name] < 1):
            raise _fail(path, f"{name} must be at least 1 per cluster")
    for name in ("occurrence_counts", "transition_counts", "cooccurrence_counts"):
        if np.any(arrays[name] < 0):
            raise _fail(path, f"{name} must not be negative")
    if np.any(arrays["smoothing"] <= 0):
        raise _fail(path, "the smoothing constants must be positive")
    if not 0.0 <= arrays["speed_target"][1] < 5.0 or abs(arrays["speed_target"][0]) > 10.0:
        raise _fail(path, "its speed target is implausible")
    try:
        metadata = json.loads(str(arrays["metadata_json"]))
        if not isinstance(metadata, dict):
            raise ValueError("not an object")
    except ValueError as exc:
        raise _fail(path, f"its metadata is not valid JSON ({exc})") from None
    if metadata.get("music_normalisation", "song-mean") not in MUSIC_NORMALISATIONS:
        raise _fail(path, f"unknown music normalisation {metadata.get('music_normalisation')!r}")
    features = metadata.get("features")
    current = _current_feature_settings()
    if isinstance(features, dict):
        diff = [k for k in ("sample_rate", "n_fft", "hop_length", "n_mels", "n_mfcc", "feature_dim")
                if k in features and features[k] != current[k]]
        if diff:
            raise _fail(path, f"it was trained with other audio feature settings ({', '.join(diff)})")
    if np.any((arrays["vocab_generated"] != 0) & (arrays["vocab_generated"] != 1)):
        raise _fail(path, "vocab_generated must hold 0 or 1 per vocabulary")
    if np.any(arrays["vocab_spread"] < 0) or np.any(arrays["vocab_spread"] > _MAX_STANDARDISED):
        raise _fail(path, "vocab_spread must be a plausible variance per vocabulary")
    vocab = GpClusters(arrays["vocab_theta"].astype(float), arrays["vocab_count"].astype(np.int64),
                       arrays["vocab_mean_window"].astype(float), arrays["vocab_generated"].astype(bool),
                       arrays["vocab_spread"].astype(float))
    music = GpClusters(arrays["music_theta"].astype(float), arrays["music_count"].astype(np.int64),
                       arrays["music_mean_window"].astype(float))
    counts = hmm.HmmCounts(arrays["occurrence_counts"].astype(float), arrays["transition_counts"].astype(float),
                           arrays["cooccurrence_counts"].astype(float))
    return Model(grid_t=arrays["grid_t"].astype(float), vocab=vocab, music=music, counts=counts,
                 smoothing=arrays["smoothing"], quat_reference=arrays["quat_reference"],
                 pose_standardizer=Standardizer(arrays["pose_mean"].astype(float), arrays["pose_std"].astype(float)),
                 music_standardizer=Standardizer(arrays["music_mean"].astype(float),
                                                 arrays["music_std"].astype(float)),
                 metadata=metadata, path=path, speed_target=arrays["speed_target"].astype(float))
