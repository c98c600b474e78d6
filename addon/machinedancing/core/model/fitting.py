# SPDX-License-Identifier: GPL-3.0-or-later
"""Fitting a model from training windows: vocabularies, music clusters, the HMM counts.

:func:`fit_model` standardises the windows (:mod:`.standardization`), clusters the dance
windows into GP vocabularies and the music windows into GP clusters (:mod:`.vocabulary`),
counts the HMM's occurrences, transitions and co-occurrences (:mod:`.hmm`), keeps the
vocabularies generation may use (:func:`copy_free_vocabularies`) and returns a
:class:`.generation.Model`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import blend, hmm
from ..errors import TrainingDataError
from .generation import (DATA_TERMS_UNKNOWN, FORMAT_NAME, FORMAT_VERSION, MIN_GENERATED_MEMBERS, NO_REPEAT_BARS,
                         REPEAT_COST, VITERBI_HORIZON, Model, Progress, TrainingLabels, _no_progress)
from .gp_clusters import GpClusters
from .model_file import _current_feature_settings
from .standardization import (MUSIC_BLOCKS, MUSIC_NORMALISATIONS, STD_FLOOR_MUSIC, STD_FLOOR_POSITION,
                              STD_FLOOR_QUATERNION, Standardizer, align_pose_windows, normalise_music,
                              pose_std_floor, quaternion_reference)

__all__ = ["TrainingDance", "fit_model", "copy_free_vocabularies", "first_copies", "training_mean_log_speed"]


#: Two training windows this close (mean squared difference per standardised element)
#: are one window danced twice: choreography copied and pasted in the editor.  The
#: vocabularies see it once (a vocabulary of two copies would generate a copy); the
#: HMM still counts every bar.
DUPLICATE_MSE = 0.03


#: A vocabulary of at most this many windows whose mean is a copy of one of them (two
#: near-identical windows, say) is not generated; in a larger one the mean passing close
#: to one member is a move several windows agree on.
COPY_CHECK_MAX_MEMBERS = 3
#: A generated vocabulary's mean rotations keep at least this quaternion norm (before normalising):
#: where members turn a bone opposite ways (one spins left, one right) their mean passes near zero and,
#: normalised, jumps by up to 160° between two samples (a fold's model spun 下半身 139° in a frame).
#: The bundled model's generated vocabularies keep at least 0.69.
MIN_ROTATION_NORM = 0.5


#: Generation keeps the dance's mean upper-body speed within this factor (in log) of the
#: training windows' mean speed, at the song's own tempo (``hmm.balanced_speed_path``).
SPEED_TOLERANCE = math.log(1.2)


def _sub_progress(progress: Progress, lo: float, hi: float) -> Progress:
    return lambda f, m: progress(lo + (hi - lo) * min(max(float(f), 0.0), 1.0), m)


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

    from .gp import DANCE_NOISE_VAR_MAX, NOISE_VAR_MAX, NOISE_VAR_MIN
    from .vocabulary_energy import MIN_ENERGY_KEPT

    min_kept = MIN_ENERGY_KEPT if min_energy_kept is None else float(min_energy_kept)
    original = first_copies(dance_z, DUPLICATE_MSE)
    unique = np.flatnonzero(original == np.arange(original.size))
    progress(0.0, f"dance vocabulary: clustering {unique.size} windows "
                  f"({original.size - unique.size} copies of others set aside)")
    k_start = None if n_vocab is None else min(int(n_vocab), unique.size)
    vocab_fit = fit_vocabulary(dance_z[unique], grid_t, n_clusters=k_start, seed=seed,
                               progress=_sub_progress(progress, 0.0, 0.75),
                               min_energy_kept=min_kept if min_kept > 0 else None,
                               noise_var_max=DANCE_NOISE_VAR_MAX)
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
        "single_window_pairs": int(vocab_fit.single_window_pairs),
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
        "vocabularies": {"noise_var_bounds": [NOISE_VAR_MIN, DANCE_NOISE_VAR_MAX],
                         "music_noise_var_bounds": [NOISE_VAR_MIN, NOISE_VAR_MAX],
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


def rotations_agree(model: "Model") -> np.ndarray:
    """(K,) bool: the vocabularies whose posterior-mean rotations keep a quaternion norm of at least
    :data:`MIN_ROTATION_NORM` at every grid sample, for every bone (before normalising)."""
    from ..motion.skeleton import POSE_ROTATION_BONES

    posts = model.vocab.posteriors(model.grid_t)
    out = np.ones(model.n_vocab, dtype=bool)
    for k, post in enumerate(posts):
        pose = model.pose_standardizer.inverse(post.mean(model.grid_t))          # (S, 79), not normalised
        norms = np.linalg.norm(pose[:, 3:].reshape(pose.shape[0], len(POSE_ROTATION_BONES), 4), axis=2)
        out[k] = bool(norms.min() >= MIN_ROTATION_NORM)
    return out


def copy_free_vocabularies(model: "Model", member_windows: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(K,) bool: the vocabularies generation may use.

    A vocabulary needs at least ``MIN_GENERATED_MEMBERS`` windows, and the mean window
    (the posterior mean, in poses) of a small one (at most ``COPY_CHECK_MAX_MEMBERS``)
    must not be a copy of one of its members: its joints
    (centred as :func:`.move_distance.window_distances` does) at least
    :data:`.move_distance.COPY_DISTANCE` from every member's, over the whole window and over
    the part no neighbour blends into (``blend.SOLO_SPAN``).  ``member_windows (N, S, 79)``
    are the raw training windows the vocabularies were fitted on, ``labels (N,)`` theirs.
    Nor may its members' rotations cancel: every bone's mean quaternion keeps a norm of at least
    :data:`MIN_ROTATION_NORM` at every sample (:func:`rotations_agree`).
    """
    from .move_distance import COPY_DISTANCE, pose_body_joints, window_distances

    out = (model.vocab.count >= MIN_GENERATED_MEMBERS) & rotations_agree(model)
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
