# SPDX-License-Identifier: GPL-3.0-or-later
"""The evaluation protocol and its report: is the model better than cut-and-paste?

Protocol (``python -m machinedancing evaluate MANIFEST -o OUTDIR``):

* **Folds.**  Leave-one-dance-out over the manifest's dances: train on the
  others, generate on the held-out dance's beat grid (and, for a dance with a
  song, on its music).  Every dance with a song is also split by time: train
  on its first two thirds of bars, generate its last third (one bar left out
  between the two, so no training window overlaps a test window).
* **Methods**, all cross-faded by :mod:`.blend` over beats 3–4 exactly as
  generation does: the model (posterior means, ``variation`` 0), the model with
  seeded posterior samples (``variation`` > 0), both timed within each beat by
  the model's beat accent (:mod:`.beat_accent`) as generation times them, random cut-and-paste of
  training windows, music-similarity retrieval (when the training set and the
  target both have music) and the real dance.
* **Seeds.**  Run s trains the model with clustering seed s and generates with
  seed s; cut-and-paste draws with seed s.  Retrieval and the real dance do not
  depend on the seed.  Tables give mean ± standard deviation over seeds.
* **Measures** (:mod:`.metrics`, on the FK joints of the 22 body bones at
  ``fps``): beat alignment (FACT, Bailando) against the grid's beats; foot
  skating; jerk at window joins and inside windows; novelty of each window
  against the training windows and diversity between windows, on the part of
  each window only it plays (t ∈ [0, 0.5): beats 1–2), sampled on the shared
  window grid; diversity between the dances of different seeds; FID_k and
  FID_g of per-window features against the held-out real dance.

Everything a run needs is baked once per dance (VMD → poses at exact
fractional frames, :func:`.bake.bake_motion`), so the model is the only thing
trained per fold and seed.

Shapes: T frames, N bars (windows), S window samples, J joints, 79 pose dims.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from . import baselines, metrics
from ..model import blend
from ..model.beat_accent import DEFAULT_BEAT_ACCENT, accented_positions
from ..motion.skeleton import STANDARD

__all__ = [
    "EVAL_FPS", "DEFAULT_SEEDS", "DEFAULT_VARIATION", "TIME_SPLIT_FRACTION", "NOVELTY_CORE",
    "COPY_THRESHOLD", "MUSIC_DIM", "EvalDance", "Fold", "load_dances", "make_folds",
    "default_train_model", "ModelMethod", "PastedMethod", "RealMethod", "EvaluationResult",
    "evaluate", "check_targets", "write_report",
]

EVAL_FPS = 30.0
DEFAULT_SEEDS = 3
#: Scale of the posterior sample added for the "model, sampled" row.
DEFAULT_VARIATION = 0.5
#: The time split: this fraction of a song's bars trains, the rest is generated.
TIME_SPLIT_FRACTION = 2.0 / 3.0
#: The part of a window that no neighbour blends into (normalised time).
NOVELTY_CORE = blend.SOLO_SPAN
#: A window nearer than this (MMD units, mean joint distance; ≈ 4 mm) to a training window is a copy.
COPY_THRESHOLD = metrics.COPY_DISTANCE
MUSIC_DIM = 32

Progress = Callable[[float, str], None]


def _no_progress(fraction: float, message: str = "") -> None:
    return None


# ----------------------------------------------------------------------------- dances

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
    """

    name: str
    grid: object
    bars: np.ndarray
    pose_at: Callable[[np.ndarray], np.ndarray]
    pose_windows: np.ndarray
    music_windows: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def has_music(self) -> bool:
        return self.music_windows is not None

    def restrict(self, keep_bars, suffix: str) -> "EvalDance":
        """The same dance on a subset of its bars (a consecutive run)."""
        keep = np.isin(self.bars, np.asarray(keep_bars))
        return EvalDance(name=f"{self.name} {suffix}", grid=self.grid, bars=self.bars[keep],
                         pose_at=self.pose_at, pose_windows=self.pose_windows[keep],
                         music_windows=None if self.music_windows is None else self.music_windows[keep],
                         info=dict(self.info, part=suffix))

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

    The windows are training's own (:func:`.pipeline.dance_windows`): a beats file or
    detected beats for a song (the motion's grid is the song's shifted by
    ``audio_offset_frames``), BPM + downbeat frame, or estimated from the motion; only
    bars whose whole window lies inside the dance (and song) count, and at least two.
    ``pose_at`` bakes the VMD at the frames a song time maps to.

    Raises:
        UserInputError: a manifest, VMD, song or grid that cannot be used.
    """
    from .. import manifest as manifest_mod
    from ..errors import TrainingDataError
    from ..pipeline import dance_windows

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
                             pose_windows=d.pose_windows, music_windows=d.music_windows, info=info))
    progress(1.0, f"{len(out)} dances")
    return out


# ----------------------------------------------------------------------------- folds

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


# ----------------------------------------------------------------------------- the model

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


# ----------------------------------------------------------------------------- methods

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
    vocabularies are chosen from the target's music windows and tempo exactly as
    :meth:`..model.generation.Model.generate` does (:meth:`~..model.generation.Model.choose_vocabularies`:
    Viterbi with no vocabulary recurring within a few bars, the speed prior at the
    target's tempo), and its windows are sampled at the beat-accented positions
    (:func:`.beat_accent.accented_positions` with the model's ``beat_accent``).
    Without music (a music-free model or target) the music
    emission is the same for every vocabulary and the tempo and the HMM decide.
    ``sequence="prior sample"`` draws the sequence from the HMM prior (initial and
    transition probabilities) with the run's seed instead.  Each
    window's poses come from :meth:`~..model.generation.Model.window_poses` with one
    generator seeded by ``seed`` drawn window by window, cross-faded by
    :mod:`.blend`, exactly as in generation.
    """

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


# ----------------------------------------------------------------------------- measuring

BODY = metrics.body_joint_indices(STANDARD)
_BODY_NAMES = tuple(STANDARD.names[i] for i in BODY)
_KINETIC = [_BODY_NAMES.index(n) for n in metrics.KINETIC_JOINTS]
_SOLES = [_BODY_NAMES.index(n) for n, _ in metrics.SOLE_JOINTS]
_SOLE_REST = [h for _, h in metrics.SOLE_JOINTS]
_ROOT = _BODY_NAMES.index("センター")


def frame_times_of(target: EvalDance, fps: float) -> np.ndarray:
    """(T,) frame times k / fps covering the target's windows (first window start .. last window end)."""
    t0 = float(target.grid.position_to_time(float(target.bars[0]) - 0.5))
    t1 = float(target.grid.position_to_time(float(target.bars[-1]) + 1.0))
    k0, k1 = int(math.ceil(t0 * fps - 1e-9)), int(math.floor(t1 * fps - 1e-9))
    return np.arange(k0, k1 + 1) / fps


def _window_sample_layout(target: EvalDance) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique times of every window sample, and (N, S) indices into them."""
    pos = np.asarray(target.bars, dtype=float)[:, None] + _grid_t()[None, :]
    key = np.round(pos * 1e6).astype(np.int64)
    uniq, inverse = np.unique(key.reshape(-1), return_inverse=True)
    times = np.asarray(target.grid.position_to_time(uniq / 1e6), dtype=float)
    return times, inverse.reshape(pos.shape)


def core_mask() -> np.ndarray:
    """(S,) the window samples of its unblended half bar (t ∈ [0, 0.5))."""
    return blend.solo_mask(_grid_t())


def window_features(joints, frame_times, grid, bars, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-window kinetic (N, 18) and geometric (N, 12) features from (T, 22, 3) joints at frame_times."""
    pos = np.asarray(grid.time_to_position(frame_times), dtype=float)
    kin, geo = [], []
    for n in np.asarray(bars):
        sel = (pos >= n - 0.5) & (pos < n + 1.0)
        seg = joints[sel]
        if seg.shape[0] < 3:
            continue
        kin.append(metrics.kinetic_features(seg, fps, _KINETIC))
        geo.append(metrics.geometric_features(seg, _BODY_NAMES))
    return np.array(kin).reshape(-1, 3 * len(_KINETIC)), np.array(geo).reshape(-1, len(metrics.GEOMETRIC_FEATURES))


@dataclass
class Rendered:
    """One method's dance for one fold and seed, ready to measure."""

    joints: np.ndarray          # (T, 22, 3) at the fold's frame times
    window_joints: np.ndarray   # (N, S, 22, 3) on the window grid
    labels: np.ndarray | None   # per bar: vocabulary (model) or [source, bar] (baselines)
    pose: np.ndarray            # (T, 79)


def render_method(method, frame_times, sample_times, sample_index) -> Rendered:
    pose = method.render(frame_times)
    samples = method.render(sample_times)
    return Rendered(joints=metrics.pose_body_joints(pose),
                    window_joints=metrics.pose_body_joints(samples[sample_index]),
                    labels=method.labels, pose=pose)


def measure(r: Rendered, ctx: dict) -> dict:
    """Every per-run metric of one rendered dance (see :mod:`.metrics`)."""
    fps = ctx["fps"]
    times = ctx["frame_times"]
    ba = metrics.beat_alignment(r.joints, fps, ctx["music_beats"], start_time=float(times[0]))
    fs = metrics.foot_skating(r.joints, fps, _SOLES, _SOLE_REST)
    jj = metrics.join_jerk(r.joints, fps, ctx["frame_positions"])
    core = r.window_joints[:, ctx["core"]]
    nov = metrics.novelty(core, ctx["train_core"], root_index=_ROOT)
    kin, geo = window_features(r.joints, times, ctx["grid"], ctx["bars"], fps)
    out = {
        "speed": float(metrics.joint_speed(r.joints, fps).mean()),
        "ba_fact": ba.fact, "ba_bailando": ba.bailando,
        "motion_beats_per_music_beat": ba.motion_beats_bailando.size / max(ba.num_music_beats, 1),
        "skating": fs.per_second, "contact_fraction": fs.contact_fraction,
        "jerk_joins": jj.at_joins, "jerk_inside": jj.inside, "jerk_ratio": jj.ratio,
        "novelty": float(nov.mean()), "novelty_min": float(nov.min()),
        "copies": float(np.mean(nov < COPY_THRESHOLD)),
        "diversity": metrics.diversity(core, root_index=_ROOT),
        "fid_k": metrics.feature_frechet_distance(kin, ctx["real_kinetic"]),
        "fid_g": metrics.feature_frechet_distance(geo, ctx["real_geometric"]),
    }
    return out


#: (key, column title, format) of the per-run metrics in the report's tables.
METRIC_COLUMNS = (
    ("speed", "mean speed (u/s)", "{:.1f}"),
    ("ba_fact", "BA FACT ↑", "{:.3f}"),
    ("ba_bailando", "BA Bailando ↑", "{:.3f}"),
    ("motion_beats_per_music_beat", "motion beats / music beat", "{:.2f}"),
    ("skating", "skating (u/s) ↓", "{:.3f}"),
    ("jerk_joins", "jerk at joins (u/s³) ↓", "{:.0f}"),
    ("jerk_inside", "jerk inside (u/s³)", "{:.0f}"),
    ("jerk_ratio", "joins / inside", "{:.2f}"),
    ("novelty", "novelty (u)", "{:.3f}"),
    ("copies", "copies", "{:.2f}"),
    ("diversity", "diversity (u)", "{:.3f}"),
    ("fid_k", "FID_k ↓", "{:.2f}"),
    ("fid_g", "FID_g ↓", "{:.2f}"),
)


# ----------------------------------------------------------------------------- the run

@dataclass
class EvaluationResult:
    """All numbers of a run.

    Attributes:
        folds: per fold ``{"name", "kind", "target", "train", "bars", "methods": {key: {"label",
            "runs": [metrics per seed], "seed_diversity"}}, "training_seconds": [...], "notes": [...]}``.
        dances: per dance facts.
        settings: fps, seeds, variation, K, parameters.
        figures: file names of the PNGs written (filled by :func:`write_report`).
        seconds: wall time of the run.
        examples: per fold, seed 0's rendered dances (for the figures).
    """

    folds: list[dict]
    dances: list[dict]
    settings: dict
    seconds: float = 0.0
    figures: list[str] = field(default_factory=list)
    examples: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"folds": self.folds, "dances": self.dances, "settings": self.settings,
                "seconds": self.seconds, "figures": self.figures}


def _fold_context(fold: Fold, fps: float, train_cache: dict) -> dict:
    target = fold.target
    frame_times = frame_times_of(target, fps)
    grid = target.grid
    mb = np.asarray(grid.times, dtype=float)
    train_core = np.concatenate([train_cache[id(d)]["core"] for d in fold.train])
    return {"fps": fps, "frame_times": frame_times, "frame_positions": grid.time_to_position(frame_times),
            "music_beats": mb[(mb >= frame_times[0]) & (mb <= frame_times[-1])], "grid": grid,
            "bars": target.bars, "core": core_mask(), "train_core": train_core}


def _training_cache(d: EvalDance) -> dict:
    wj = metrics.pose_body_joints(d.pose_windows)
    return {"core": wj[:, core_mask()]}


def evaluate(dances: Sequence[EvalDance], *, seeds: int = DEFAULT_SEEDS, fps: float = EVAL_FPS,
             variation: float = DEFAULT_VARIATION, n_vocab: int | None = None, n_music: int | None = None,
             time_split: bool = True, train_model=default_train_model,
             progress: Progress | None = None) -> EvaluationResult:
    """Run the protocol (module docstring) on loaded dances.

    Args:
        dances: from :func:`load_dances` (or made by hand).
        seeds: runs per fold (seeds 0 .. seeds - 1).
        fps: frame rate the metrics are measured at.
        variation: the scale of the posterior sample of the "model, sampled" row (0: no such row).
        n_vocab, n_music: K and Kz for every fold's model (None: chosen by BIC, slower).
        time_split: also run the time-split folds.
        train_model: ``(train dances, seed=, n_vocab=, n_music=) -> TrainedModel`` (tests pass a stand-in).
        progress: ``progress(fraction, message)``.
    """
    progress = progress or _no_progress
    t_start = time.perf_counter()
    if seeds < 1:
        raise ValueError("at least one seed is needed")
    folds = make_folds(dances, time_split=time_split)
    if not folds:
        from ..errors import TrainingDataError

        raise TrainingDataError("nothing to evaluate: give at least two dances, or one dance with its song "
                                "(at least 8 bars) for the time split")
    caches = {}
    feature_cache: dict = {}
    results = []
    examples = {}
    steps = len(folds) * seeds
    step = 0
    for fold in folds:
        for d in fold.train:
            if id(d) not in caches:
                caches[id(d)] = _training_cache(d)
        ctx = _fold_context(fold, fps, caches)
        target = fold.target
        sample_times, sample_index = _window_sample_layout(target)
        real = render_method(RealMethod(target), ctx["frame_times"], sample_times, sample_index)
        ctx["real_kinetic"], ctx["real_geometric"] = window_features(real.joints, ctx["frame_times"],
                                                                     target.grid, target.bars, fps)
        sources = [d.source() for d in fold.train]
        fold_out = {"name": fold.name, "kind": fold.kind, "target": target.name,
                    "train": [d.name for d in fold.train], "bars": int(target.bars.size),
                    "train_windows": int(sum(d.bars.size for d in fold.train)),
                    "music": bool(target.has_music), "methods": {}, "training_seconds": [], "notes": [],
                    "vocab_sizes": []}
        methods: dict[str, dict] = {}

        def add(key, label, metrics_, rendered=None, seed=0):
            entry = methods.setdefault(key, {"label": label, "runs": [], "_joints": []})
            entry["runs"].append(metrics_)
            if rendered is not None:
                entry["_joints"].append(rendered.joints)
                if seed == 0:
                    examples.setdefault(fold.name, {})[key] = rendered

        real_metrics = measure(real, ctx)
        real_metrics["fid_k"] = real_metrics["fid_g"] = float("nan")  # the reference itself
        add("real", "real dance", real_metrics, real)
        # the training dances themselves, as a yardstick of real-vs-real distribution distance
        train_kin, train_geo = [], []
        for d in fold.train:
            k_, g_ = _source_features(d, fps, feature_cache)
            train_kin.append(k_)
            train_geo.append(g_)
        yard = {"fid_k": metrics.feature_frechet_distance(np.concatenate(train_kin), ctx["real_kinetic"]),
                "fid_g": metrics.feature_frechet_distance(np.concatenate(train_geo), ctx["real_geometric"])}
        retrieval = None
        if target.has_music and any(s.music_windows is not None for s in sources):
            choices = baselines.retrieval_choices(sources, target.music_windows)
            retrieval = PastedMethod("retrieval", "music retrieval", sources, choices, target)
            r = render_method(retrieval, ctx["frame_times"], sample_times, sample_index)
            add("retrieval", retrieval.label, measure(r, ctx), r)
        for seed in range(seeds):
            progress(step / steps, f"{fold.name}: seed {seed}: training")
            trained = train_model(fold.train, seed=seed, n_vocab=n_vocab, n_music=n_music)
            fold_out["training_seconds"].append(round(trained.seconds, 2))
            fold_out["vocab_sizes"].append(int(getattr(trained.model, "n_vocab", 0)))
            if trained.note and trained.note not in fold_out["notes"]:
                fold_out["notes"].append(trained.note)
            progress((step + 0.6) / steps, f"{fold.name}: seed {seed}: generating and measuring")
            m0 = ModelMethod("model", "model (posterior mean)", trained, target, seed=seed, variation=0.0)
            r = render_method(m0, ctx["frame_times"], sample_times, sample_index)
            add("model", m0.label, measure(r, ctx), r, seed)
            if seed == 0:
                examples.setdefault(fold.name, {})["_classified"] = classify_windows(trained.model,
                                                                                     target.pose_windows)
            if variation > 0:
                mv = ModelMethod("model_sampled", f"model (variation {variation:g})", trained, target,
                                 seed=seed, variation=variation)
                r = render_method(mv, ctx["frame_times"], sample_times, sample_index)
                add("model_sampled", mv.label, measure(r, ctx), r, seed)
            cp = PastedMethod("cut_and_paste", "random cut-and-paste", sources,
                              baselines.random_choices(sources, target.bars.size, seed=seed), target)
            r = render_method(cp, ctx["frame_times"], sample_times, sample_index)
            add("cut_and_paste", cp.label, measure(r, ctx), r, seed)
            step += 1
        for key, entry in methods.items():
            joints = entry.pop("_joints")
            entry["seed_diversity"] = metrics.sequence_diversity(joints) if len(joints) > 1 else float("nan")
            entry["deterministic"] = key in ("real", "retrieval")
        methods["training_real"] = {"label": "training dances (real, FID yardstick)", "runs": [yard],
                                    "seed_diversity": float("nan"), "deterministic": True}
        fold_out["methods"] = methods
        results.append(fold_out)
    progress(1.0, "done")
    settings = {
        "fps": fps, "seeds": seeds, "variation": variation, "n_vocab": n_vocab, "n_music": n_music,
        "beat_sigma_s": metrics.BEAT_SIGMA_S, "fact_order_s": metrics.FACT_ORDER_S,
        "bailando_smooth_s": metrics.BAILANDO_SMOOTH_S, "contact_height": metrics.CONTACT_HEIGHT,
        "contact_speed": metrics.CONTACT_SPEED, "copy_threshold": COPY_THRESHOLD,
        "novelty_core": list(NOVELTY_CORE), "beat_accent": DEFAULT_BEAT_ACCENT,
        "time_split_fraction": TIME_SPLIT_FRACTION,
        "kinetic_joints": list(metrics.KINETIC_JOINTS), "geometric_features": list(metrics.GEOMETRIC_FEATURES),
    }
    dance_facts = [dict({"name": d.name, "windows": int(d.bars.size), "music": d.has_music}, **d.info)
                   for d in dances]
    res = EvaluationResult(folds=results, dances=dance_facts, settings=settings,
                           seconds=round(time.perf_counter() - t_start, 1))
    res.examples = {"_folds": {f.name: f for f in folds}, **examples}
    return res


def _source_features(d: EvalDance, fps: float, cache: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per-window features of a (training) dance at ``fps``, cached per dance part (in ``cache``)."""
    if id(d) not in cache:
        times = frame_times_of(d, fps)
        joints = metrics.pose_body_joints(d.pose_at(times))
        cache[id(d)] = window_features(joints, times, d.grid, d.bars, fps)
    return cache[id(d)]


# ----------------------------------------------------------------------------- summaries and targets

def _stats(values) -> tuple[float, float, int]:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return float("nan"), float("nan"), 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size)


def method_stats(fold: dict, key: str, metric: str) -> tuple[float, float, int]:
    """Mean, standard deviation (over seeds) and count of one metric of one method in one fold."""
    entry = fold["methods"].get(key)
    if entry is None:
        return float("nan"), float("nan"), 0
    return _stats([run.get(metric) for run in entry["runs"]])


def overall(result: EvaluationResult, key: str, metric: str, kinds=None) -> float:
    """Mean over folds (of the given kinds) of a method's per-fold mean.

    The joins / inside jerk ratio is the ratio of the two means instead (a mean of
    ratios is dominated by folds whose inside jerk is near zero).
    """
    if metric == "jerk_ratio":
        joins = overall(result, key, "jerk_joins", kinds)
        inside = overall(result, key, "jerk_inside", kinds)
        return joins / inside if inside > 0 else float("nan")
    vals = []
    for f in result.folds:
        if kinds is not None and f["kind"] not in kinds:
            continue
        m, _, n = method_stats(f, key, metric)
        if n:
            vals.append(m)
    return float(np.mean(vals)) if vals else float("nan")


def _paired(result: EvaluationResult, a: str, b: str, metric: str) -> tuple[float, float, list[str]]:
    """Mean over folds where both methods exist of each one's per-fold mean; and those folds."""
    va, vb, names = [], [], []
    for f in result.folds:
        ma, _, na = method_stats(f, a, metric)
        mb, _, nb = method_stats(f, b, metric)
        if na and nb:
            va.append(ma)
            vb.append(mb)
            names.append(f["name"])
    if not names:
        return float("nan"), float("nan"), []
    return float(np.mean(va)), float(np.mean(vb)), names


def _fold_tally(result: EvaluationResult, a: str, b: str, metric: str, better) -> str:
    """'in k of n folds (not in: ...)': the folds where ``better(mean_a, mean_b)`` holds."""
    good, bad = [], []
    for f in result.folds:
        ma, _, na = method_stats(f, a, metric)
        mb, _, nb = method_stats(f, b, metric)
        if na and nb:
            (good if better(ma, mb) else bad).append(f["name"])
    text = f"in {len(good)} of {len(good) + len(bad)} folds"
    return text + (f" (not in: {', '.join(bad)})" if bad else "")


#: The model's mean jerk at window joins may be at most this many times its jerk inside windows.
MAX_JOIN_JERK_RATIO = 1.5
#: At most this share of the model's windows may be copies of a training window.
MAX_COPIES = 0.05
#: Whole songs: the dance's upper-body speed within this band of the training dances' mean ...
SPEED_BAND = (0.7, 1.3)
#: ... and its beat alignment at the beats at least this many times that at beats moved half a beat.
MIN_BEAT_RATIO = 1.5


def check_targets(result: EvaluationResult, songs: dict | None = None) -> list[dict]:
    """The targets, each ``{"target", "holds", "model", "other", "folds", "detail"}``.

    A target is judged on the mean over the folds where both methods exist;
    the detail also says in how many single folds it holds.  ``songs`` (the
    ``song_checks.whole_song_checks``) adds the whole-song targets.
    """
    out = []
    for metric, name in (("ba_fact", "FACT"), ("ba_bailando", "Bailando")):
        m, c, folds = _paired(result, "model", "cut_and_paste", metric)
        tally = _fold_tally(result, "model", "cut_and_paste", metric, lambda x, y: x >= y)
        out.append({"target": f"beat alignment ({name}) at least matches cut-and-paste",
                    "holds": bool(folds) and m >= c, "model": m, "other": c, "folds": folds,
                    "detail": f"model {m:.3f} vs cut-and-paste {c:.3f} (mean over {len(folds)} folds); "
                              f"model ≥ cut-and-paste {tally}"})
    m, c, folds = _paired(result, "model", "cut_and_paste", "jerk_joins")
    mr, cr = overall(result, "model", "jerk_ratio"), overall(result, "cut_and_paste", "jerk_ratio")
    out.append({"target": f"jerk at joins over jerk inside at most {MAX_JOIN_JERK_RATIO}",
                "holds": bool(np.isfinite(mr)) and mr <= MAX_JOIN_JERK_RATIO, "model": mr, "other": cr,
                "folds": folds,
                "detail": f"joins / inside: model {mr:.2f} vs cut-and-paste {cr:.2f}; jerk at joins: model "
                          f"{m:.0f} vs cut-and-paste {c:.0f} u/s³"})
    nov = overall(result, "model", "novelty")
    copies = overall(result, "model", "copies")
    cp_nov = overall(result, "cut_and_paste", "novelty")
    out.append({"target": f"not a copy: at most {MAX_COPIES:.0%} of windows within {COPY_THRESHOLD} u of a "
                          "training window",
                "holds": bool(np.isfinite(copies)) and copies <= MAX_COPIES and nov > COPY_THRESHOLD,
                "model": copies, "other": cp_nov, "folds": [f["name"] for f in result.folds],
                "detail": f"copies: {copies:.1%} of the model's windows; its mean window novelty {nov:.3f} u; "
                          f"cut-and-paste {cp_nov:.3f} u"})
    for metric, name in (("fid_k", "FID_k"), ("fid_g", "FID_g")):
        m, r, folds = _paired(result, "model", "retrieval", metric)
        out.append({"target": f"distribution distance ({name}) no worse than retrieval's",
                    "holds": bool(folds) and m <= r, "model": m, "other": r, "folds": folds,
                    "detail": (f"model {m:.2f} vs retrieval {r:.2f} ({', '.join(folds)})" if folds
                               else "no fold has retrieval (needs music in training and target)")})
    if songs:
        out += _song_targets(songs)
    return out


def _song_targets(songs: dict) -> list[dict]:
    rows = songs["rows"]
    lo, hi = SPEED_BAND
    speed_ok = [r for r in rows if lo <= r["speed_ratio"] <= hi]
    real = [r for r in rows if not r["song"].startswith("synthesised")]
    beat_ok = [r for r in real if r["beat_ratio"] >= MIN_BEAT_RATIO]
    copy_ok = [r for r in rows if r["copies"] <= MAX_COPIES]

    def listing(key, fmt):
        return ", ".join(f"{r['song']} {fmt.format(r[key])}" for r in rows if key in r)
    return [
        {"target": f"moves on every song: speed {lo}–{hi}× the training dances' mean", "holds": len(speed_ok) == len(rows),
         "model": None, "other": None, "folds": [r["song"] for r in rows],
         "detail": f"{len(speed_ok)} of {len(rows)} songs: " + listing("speed_ratio", "{:.2f}×")},
        {"target": f"on the beat: (FACT + Bailando) at the beats ≥ {MIN_BEAT_RATIO}× at beats moved half a beat",
         "holds": bool(real) and len(beat_ok) == len(real), "model": None, "other": None,
         "folds": [r["song"] for r in real],
         "detail": f"{len(beat_ok)} of {len(real)} real songs: "
                   + ", ".join(f"{r['song']} {r['beat_ratio']:.2f}" for r in real)},
        {"target": f"whole songs not copies: at most {MAX_COPIES:.0%} of windows", "holds": len(copy_ok) == len(rows),
         "model": None, "other": None, "folds": [r["song"] for r in rows],
         "detail": f"{len(copy_ok)} of {len(rows)} songs: " + listing("copies", "{:.0%}")},
    ]


# ----------------------------------------------------------------------------- figures

def _stick_segments() -> list[tuple[int, int]]:
    segs = []
    for j_body, j in enumerate(BODY):
        p = STANDARD.parents[j]
        if p >= 0 and p in BODY:
            segs.append((int(np.flatnonzero(BODY == p)[0]), j_body))
    return segs


def figure_vocabulary_timeline(path, fold: Fold, example: dict, result_fold: dict) -> None:
    """Per-bar vocabulary timeline over the beat grid: the model's choice, and the real dance's nearest vocabulary."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = fold.target
    grid = target.grid
    bars = np.asarray(target.bars)
    starts = np.asarray(grid.position_to_time(bars.astype(float)), dtype=float)
    ends = np.asarray(grid.position_to_time(bars.astype(float) + 1.0), dtype=float)
    rows = [("model", example.get("model").labels if example.get("model") is not None else None)]
    if example.get("_classified") is not None:
        rows.append(("real → nearest vocab.", example["_classified"]))
    k = int(max([np.max(r) for _, r in rows if r is not None] + [1])) + 1
    cmap = plt.get_cmap("tab20" if k <= 20 else "hsv", max(k, 2))
    fig, ax = plt.subplots(figsize=(12, 1.2 + 0.7 * len(rows)))
    for i, (name, labels) in enumerate(rows):
        if labels is None:
            continue
        y = len(rows) - 1 - i
        for s, e, v in zip(starts, ends, np.asarray(labels).reshape(-1)):
            ax.broken_barh([(s, e - s)], (y + 0.1, 0.8), facecolors=cmap(int(v) % cmap.N), edgecolor="white")
            if e - s > 0.9:
                ax.text((s + e) / 2, y + 0.5, str(int(v)), ha="center", va="center", fontsize=6)
    beats = np.asarray(grid.times)
    beats = beats[(beats >= starts[0]) & (beats <= ends[-1])]
    for b in beats:
        ax.axvline(b, color="0.85", lw=0.5, zorder=0)
    ax.set_yticks([len(rows) - 1 - i + 0.5 for i in range(len(rows))])
    ax.set_yticklabels([r[0] for r in rows])
    ax.set_xlim(starts[0], ends[-1])
    ax.set_xlabel("time (s); grey lines: beats")
    agree = ""
    if len(rows) == 2 and rows[0][1] is not None:
        agree = f"; model = real's nearest on {np.mean(np.asarray(rows[0][1]) == np.asarray(rows[1][1])):.0%} of bars"
    ax.set_title(f"{fold.name}: dance vocabulary per bar (seed 0){agree}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_speed_vs_beats(path, fold: Fold, example: dict, ctx_times, fps: float, bars_shown: int = 8) -> None:
    """Mean joint speed of each method over a few bars, against the music beats."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = fold.target
    grid = target.grid
    b0 = float(target.bars[min(1, target.bars.size - 1)])
    t0 = float(grid.position_to_time(b0))
    t1 = float(grid.position_to_time(min(b0 + bars_shown, float(target.bars[-1]) + 1.0)))
    keys = [k for k in ("real", "model", "model_sampled", "cut_and_paste", "retrieval") if k in example]
    fig, axes = plt.subplots(len(keys), 1, figsize=(12, 1.6 * len(keys)), sharex=True, squeeze=False)
    beats = np.asarray(grid.times)
    beats = beats[(beats >= t0) & (beats <= t1)]
    bar_lines = np.asarray(grid.position_to_time(np.arange(math.ceil(b0), math.floor(b0 + bars_shown) + 1)))
    bar_lines = bar_lines[(bar_lines >= t0 - 1e-9) & (bar_lines <= t1 + 1e-9)]
    for ax, key in zip(axes[:, 0], keys):
        r = example[key]
        speed = metrics.joint_speed(r.joints, fps)
        st = metrics.speed_times(r.joints.shape[0], fps, float(ctx_times[0]))
        sel = (st >= t0) & (st <= t1)
        ax.plot(st[sel], speed[sel], lw=1.0, color="C0")
        mb = metrics.motion_beats_bailando(r.joints, fps, start_time=float(ctx_times[0]))
        mb = mb[(mb >= t0) & (mb <= t1)]
        ax.plot(mb, np.interp(mb, st, speed), "v", color="C3", ms=4, label="motion beats")
        for b in beats:
            ax.axvline(b, color="0.75", lw=0.6)
        for b in bar_lines:
            ax.axvline(b, color="0.3", lw=1.0)
        ax.set_ylabel("u/s", fontsize=7)
        ax.set_xlim(t0, t1)
        ax.set_title(_LABELS.get(key, key), fontsize=8, loc="left")
    axes[-1, 0].set_xlabel("time (s); grey: beats, dark: bar lines; ▼ motion beats (Bailando)")
    fig.suptitle(f"{fold.name}: mean joint speed against the music beats (seed 0)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


_LABELS = {"real": "real dance", "model": "model (posterior mean)", "model_sampled": "model (sampled)",
           "cut_and_paste": "random cut-and-paste", "retrieval": "music retrieval"}


def figure_filmstrip(path, fold: Fold, example: dict, ctx_times, bars_shown: int = 2) -> None:
    """Front-view stick figures on every beat of a few bars, one row per method."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = fold.target
    grid = target.grid
    b0 = float(target.bars[min(2, target.bars.size - 1)])
    positions = b0 + np.arange(4 * bars_shown) / 4.0
    times = np.asarray(grid.position_to_time(positions))
    idx = np.clip(np.searchsorted(ctx_times, times), 0, len(ctx_times) - 1)
    keys = [k for k in ("real", "model", "model_sampled", "cut_and_paste", "retrieval") if k in example]
    segs = _stick_segments()
    fig, axes = plt.subplots(len(keys), len(idx), figsize=(1.1 * len(idx), 1.45 * len(keys)), squeeze=False)
    for row, key in enumerate(keys):
        joints = example[key].joints
        for col, i in enumerate(idx):
            ax = axes[row, col]
            p = joints[i]
            x = p[:, 0] - p[_ROOT, 0]
            for a, b in segs:
                ax.plot([x[a], x[b]], [p[a, 1], p[b, 1]], color="C0" if key == "real" else "C1", lw=1.5)
            ax.set_xlim(-9, 9)
            ax.set_ylim(-1, 21)
            ax.set_aspect("equal")
            ax.axis("off")
            if row == 0:
                ax.set_title(f"bar {int(positions[col])} beat {int(round(4 * (positions[col] % 1))) + 1}", fontsize=7)
            if col == 0:
                ax.set_ylabel(_LABELS.get(key, key), fontsize=7)
                ax.axis("on")
                ax.set_xticks([])
                ax.set_yticks([])
                for side in ax.spines.values():
                    side.set_visible(False)
    fig.suptitle(f"{fold.name}: poses on the beats (front view, seed 0)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- the report

def _fmt(value, fmt: str) -> str:
    if value is None or not np.isfinite(value):
        return "—"
    return fmt.format(value)


def _cell(fold: dict, key: str, metric: str, fmt: str) -> str:
    m, s, n = method_stats(fold, key, metric)
    if not n:
        return "—"
    entry = fold["methods"][key]
    if n > 1 and not entry.get("deterministic"):
        return f"{_fmt(m, fmt)} ± {_fmt(s, fmt)}"
    return _fmt(m, fmt)


_METHOD_ORDER = ("model", "model_sampled", "cut_and_paste", "retrieval", "real",
                 "training_real")


def _fold_table(fold: dict) -> list[str]:
    cols = METRIC_COLUMNS
    lines = ["| method | " + " | ".join(c[1] for c in cols) + " | seed diversity (u) |",
             "|---|" + "---|" * (len(cols) + 1)]
    for key in _METHOD_ORDER:
        if key not in fold["methods"]:
            continue
        entry = fold["methods"][key]
        cells = [_cell(fold, key, c[0], c[2]) for c in cols]
        lines.append(f"| {entry['label']} | " + " | ".join(cells) + f" | {_fmt(entry.get('seed_diversity'), '{:.3f}')} |")
    return lines


def _summary_table(result: EvaluationResult) -> list[str]:
    cols = METRIC_COLUMNS
    lines = ["| method | folds | " + " | ".join(c[1] for c in cols) + " |",
             "|---|---|" + "---|" * len(cols)]
    for key in _METHOD_ORDER:
        folds = [f for f in result.folds if key in f["methods"]]
        if not folds:
            continue
        label = folds[0]["methods"][key]["label"]
        cells = [_fmt(overall(result, key, c[0]), c[2]) for c in cols]
        lines.append(f"| {label} | {len(folds)} | " + " | ".join(cells) + " |")
    return lines


def _close_text(result: EvaluationResult, target: str) -> str:
    """Why a target is missed, with the run's own figures."""
    sp_model, sp_real = overall(result, "model", "speed"), overall(result, "real", "speed")
    speeds = (f"The model moves at {sp_model:.1f} u/s on average against the real dances' {sp_real:.1f} u/s. ")
    if target.startswith("beat"):
        mb_m = overall(result, "model", "motion_beats_per_music_beat")
        mb_r = overall(result, "real", "motion_beats_per_music_beat")
        return (f"{speeds}Motion beats per music beat: model {mb_m:.2f}, real {mb_r:.2f}. A vocabulary's mean "
                "window keeps the accents its members share (members registered within 1/16 bar); accents "
                "that differ between members still average out.")
    if target.startswith("jerk"):
        return ("Windows of different vocabularies meet in the linear cross-fade over beats 3–4: where the two "
                "disagree, the fade's start and end put a kink in the velocity.")
    if target.startswith("not a copy"):
        return ("A vocabulary of few windows generates a mean close to them; small vocabularies whose mean is "
                "a copy of a member are not generated, larger ones may pass close to a member.")
    return (f"{speeds}Pasted real windows keep real speeds and poses, so they sit closer to the real "
            "distribution; a vocabulary's mean keeps about 60–75 % of its members' energy (MODEL_CARD.md).")


def write_report(result: EvaluationResult, outdir, *, command: str = "", songs: dict | None = None) -> Path:
    """Write ``outdir/report.md``, ``outdir/results.json`` and the PNG figures; return the report's path.

    ``songs`` (``song_checks.whole_song_checks``) adds the whole-song section, with the
    contact sheets ``outdir/sheets/NAME.png`` that ``blender_scripts/report_sheets.py`` renders
    (linked when present)."""
    from ..fileio import atomic_output

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    folds_by_name = result.examples.get("_folds", {})
    fig_fold = next((f for f in result.folds if f["kind"] == "time split"), result.folds[0])
    fold_obj = folds_by_name.get(fig_fold["name"])
    example = result.examples.get(fig_fold["name"], {})
    figures = []
    if fold_obj is not None and example:
        times = frame_times_of(fold_obj.target, result.settings["fps"])
        for name, fn in (("vocabulary_timeline.png", lambda p: figure_vocabulary_timeline(p, fold_obj, example, fig_fold)),
                         ("speed_vs_beats.png", lambda p: figure_speed_vs_beats(p, fold_obj, example, times,
                                                                                 result.settings["fps"])),
                         ("filmstrip.png", lambda p: figure_filmstrip(p, fold_obj, example, times))):
            with atomic_output(outdir / name) as tmp:
                fn(tmp)
            figures.append(name)
    result.figures = figures

    s = result.settings
    targets = check_targets(result, songs)
    lines = ["# MachineDancing evaluation report", ""]
    if command:
        lines += [f"Made by `{command}` in {result.seconds:.0f} s "
                  f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}).", ""]
    lines += ["Does the model (GP dance vocabularies + mixture-GP HMM) make dances that follow the beat, "
              "join smoothly, are not copies, and look like real dance — compared with pasting real "
              "windows (random cut-and-paste, music-similarity retrieval) and with the real dance?", ""]
    lines += ["## Targets", "", "| target | holds | figures |", "|---|---|---|"]
    for t in targets:
        lines.append(f"| {t['target']} | {'yes' if t['holds'] else '**no**'} | {t['detail']} |")
    missed = [t for t in targets if not t["holds"]]
    if missed:
        lines += ["", "Missed targets, and why:", ""]
        for t in missed:
            lines.append(f"- **{t['target']}** — {t['detail']}. {_close_text(result, t['target'])}")
    if songs:
        from .song_checks import markdown_section

        lines += [""] + markdown_section(songs["rows"], songs["speeds"],
                                         credit=f"Model: {songs['model']}. The four real songs are by Muldjord "
                                                "(CC BY-SA 3.0), not part of this repository.")
        sheets = sorted((outdir / "sheets").glob("*.png")) if (outdir / "sheets").is_dir() else []
        if sheets:
            lines += ["Contact sheets (Workbench; 8 frames over 2 bars, one per beat): the generated dance "
                      "(top row) beside a real training dance at a similar tempo (bottom row).", ""]
            lines += [f"![{p.stem}](sheets/{p.name})" for p in sheets] + [""]
    lines += ["", "## Summary over folds", "",
              f"Mean over folds of each fold's mean over {s['seeds']} seed(s); a method appears in the folds "
              "where it applies (retrieval needs music in training and target).", ""]
    lines += _summary_table(result)
    lines += ["", "## Folds", ""]
    for f in result.folds:
        lines += [f"### {f['name']} ({f['kind']})", "",
                  f"Target: {f['target']} ({f['bars']} bars{', with its song' if f['music'] else ', no song'}); "
                  f"trained on {', '.join(f['train'])} ({f['train_windows']} windows); K = "
                  f"{', '.join(str(k) for k in f['vocab_sizes'])} per seed; training "
                  f"{', '.join(f'{x:.0f}' for x in f['training_seconds'])} s.", ""]
        for note in f["notes"]:
            lines += [f"Note: {note}.", ""]
        lines += _fold_table(f) + [""]
    if figures:
        lines += ["## Figures", "", f"From the fold *{fig_fold['name']}*, seed 0.", ""]
        captions = {
            "vocabulary_timeline.png": "Dance vocabulary chosen for each bar by the model, and the vocabulary "
                                       "that best explains the real dance's window on that bar.",
            "speed_vs_beats.png": "Mean joint speed (FK body joints) against the music beats; ▼ marks the "
                                  "motion beats (speed minima) the Bailando score uses.",
            "filmstrip.png": "Poses on every beat of two bars, front view (stick figures from the FK joints).",
        }
        for name in figures:
            lines += [f"![{name}]({name})", "", captions[name], ""]
    lines += ["## Dances", "", "| dance | windows | song | grid | tempo (BPM) |", "|---|---|---|---|---|"]
    for d in result.dances:
        lines.append(f"| {d['name']} | {d['windows']} | {d.get('audio', '—')} | {d.get('grid', '')} | "
                     f"{d.get('tempo_bpm', '')} |")
    lines += ["", "## Protocol and definitions", "",
              "- Folds: leave-one-dance-out (train on the other dances, generate on the held-out dance's beat "
              "grid and, if it has one, its song); each dance with a song is also split by time (train on its "
              f"first {s['time_split_fraction']:.0%} of bars, one bar left out, generate the rest).",
              f"- Seeds 0..{s['seeds'] - 1}: run s trains the model with clustering seed s and generates with "
              "seed s; cut-and-paste draws with seed s. Retrieval and the real dance do not depend on the seed. "
              "± is the standard deviation over seeds. Seed diversity: mean per-frame joint distance between "
              "the dances of different seeds.",
              f"- Model rows: posterior means (variation 0), and posterior means + {s['variation']:g} × (a seeded "
              "posterior sample − the mean), timed within each beat by the beat accent α = "
              f"{s.get('beat_accent', 0.0):g} (beat_accent.py: slow on the beat, quick between). K = "
              + (str(s['n_vocab']) if s['n_vocab'] else "chosen by BIC") +
              " dance vocabularies per fold. A fold whose training set has no song trains a music-free model.",
              "- Baselines paste real training windows (exact bake of the VMD at the mapped frames) bar by bar in "
              "normalised bar time and cross-fade them with the model's own `blend.py`.",
              f"- Joints: forward kinematics of the 79-d pose on the standard skeleton, the 22 body bones (IK "
              f"targets left out), MMD units (u ≈ 8 cm), {s['fps']:g} fps.",
              f"- Beat alignment: motion beats are speed minima; FACT averages over motion beats, Bailando over "
              f"music beats, exp(-d²/2σ²) to the nearest beat of the other kind, σ = {s['beat_sigma_s']:.3f} s "
              f"(3 frames at 60 fps, both papers). FACT: summed joint speed, minima lower than everything within "
              f"±{s['fact_order_s']:.3f} s; Bailando: mean joint speed smoothed by a Gaussian of "
              f"{s['bailando_smooth_s']:.3f} s. Music beats: the grid's beats (a dance without a song: its manifest "
              "or estimated grid).",
              "- Reading the two forms: FACT averages over the dance's own motion beats, so a dance that hardly "
              "moves (few, well-placed minima) can score high; the 'motion beats / music beat' column shows it. "
              "Bailando's form averages over the music beats and so also counts beats the dance misses. For a dance "
              "without a song the beats are its manifest grid or the grid estimated from that same motion "
              "(motion_beats), which flatters the real dance there; the generated dances use the same grid.",
              f"- Foot skating: ankles and toes in contact (within {s['contact_height']} u of their rest height and "
              f"slower than {s['contact_speed']} u/s), horizontal distance slid per second, mean over the four points.",
              "- Joins: mean |third difference| × fps³ over joints; 'inside' = jerk samples whose four frames lie "
              "strictly within beats 1–2 of a bar (one window alone), 'joins' = the rest (the cross-fades and their "
              "edges). A linear cross-fade whose two windows disagree at its ends changes the velocity there by "
              "(difference) × (fade slope), which is what raises the joins / inside ratio; the ratio means little "
              "for a dance that hardly moves inside its windows.",
              f"- Novelty: each window's part t ∈ [{s['novelty_core'][0]}, {s['novelty_core'][1]}) (the half bar only "
              "it plays), 24 samples on the shared window grid, centred horizontally; mean joint distance to the "
              f"nearest training window (0 = a copy; 'copies' = share of windows under {s['copy_threshold']} u). "
              "Diversity: mean pairwise distance between the dance's own windows.",
              "- FID_k / FID_g: Fréchet distance between Gaussians fitted to per-window features (each feature "
              "standardised by the held-out real dance's windows): kinetic = RMS horizontal speed, RMS vertical "
              f"speed and mean acceleration of {', '.join(s['kinetic_joints'])}; geometric = "
              f"{'; '.join(s['geometric_features'])}. 'training dances (real)' compares the training dances' own "
              "windows with the held-out dance: the distance between two real dances. The Gaussians are fitted to "
              "a few dozen windows (16 in the time split), so read the distances as a ranking of methods on the "
              "same fold, not as absolute values.",
              ""]
    text = "\n".join(lines) + "\n"
    report = outdir / "report.md"
    with atomic_output(report) as tmp:
        tmp.write_text(text, encoding="utf-8")
    from ..model.generation import _json_default  # the model file's JSON rules (numpy scalars, arrays, paths)

    saved = result.to_json()
    if songs:
        saved["whole_songs"] = songs
    with atomic_output(outdir / "results.json") as tmp:
        tmp.write_text(json.dumps(saved, indent=1, ensure_ascii=False, default=_json_default) + "\n",
                       encoding="utf-8")
    return report
