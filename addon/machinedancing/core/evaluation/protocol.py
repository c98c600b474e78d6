# SPDX-License-Identifier: GPL-3.0-or-later
"""The evaluation protocol: is the model better than cut-and-paste?

Protocol (``python -m machinedancing evaluate MANIFEST -o OUTDIR``):

* **Folds** (:mod:`.folds`): leave-one-dance-out, and a time split of each dance with a song.
* **Methods** (:mod:`.methods`), all cross-faded by :mod:`..model.blend` over beats 3–4 exactly as
  generation does: the model (posterior means, ``variation`` 0), the model with
  seeded posterior samples (``variation`` > 0), random cut-and-paste of
  training windows, music-similarity retrieval (when the training set and the
  target both have music) and the real dance.
* **Seeds.**  Run s trains the model with clustering seed s and generates with
  seed s; cut-and-paste draws with seed s.  Retrieval and the real dance do not
  depend on the seed.  Tables give mean ± standard deviation over seeds.
* **Measures** (:mod:`.metrics`, on the FK joints of the 22 body bones at
  ``fps``): beat alignment (FACT, Bailando) against the grid's beats; foot
  skating, planted share, floor penetration and EDGE's PFC (:mod:`.foot_measures`; the model's
  dance planted as ``generate`` plants it, the baselines and the real dance as they are); jerk at window joins and inside windows; novelty of each window
  against the training windows and diversity between windows, on the part of
  each window only it plays (t ∈ [0, 0.5): beats 1–2), sampled on the shared
  window grid; diversity between the dances of different seeds; FID_k and
  FID_g of per-window features against the held-out real dance.

The report and its figures: :mod:`.report`, :mod:`.figures`.

Shapes: T frames, N bars (windows), S window samples, J joints, 79 pose dims.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import baselines, foot_measures, metrics
from ..model import blend
from ..model.beat_accent import DEFAULT_BEAT_ACCENT
from ..motion.skeleton import STANDARD
from .folds import (DEFAULT_SEEDS, DEFAULT_VARIATION, EVAL_FPS, TIME_SPLIT_FRACTION, EvalDance, Fold, Progress,
                    _grid_t, _no_progress, default_train_model, make_folds)
from .methods import ModelMethod, PastedMethod, RealMethod, classify_windows

__all__ = ["NOVELTY_CORE", "COPY_THRESHOLD", "METRIC_COLUMNS", "EvaluationResult", "evaluate", "check_targets"]

#: The part of a window that no neighbour blends into (normalised time).
NOVELTY_CORE = blend.SOLO_SPAN
#: A window nearer than this (MMD units, mean joint distance; ≈ 4 mm) to a training window is a copy.
COPY_THRESHOLD = metrics.COPY_DISTANCE


# ----------------------------------------------------------------------------- dances


# ----------------------------------------------------------------------------- folds


# ----------------------------------------------------------------------------- the model


# ----------------------------------------------------------------------------- methods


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
    """A method's dance at the frame times and on the window grid; a method that plants its feet
    (``method.plant``: the model, as ``generate`` does) is planted at the frame times
    (:func:`..motion.foot_planting.plant_feet`; the window samples, for novelty, are not)."""
    pose = method.render(frame_times)
    if getattr(method, "plant", False) and len(frame_times) > 1:
        from ..motion.foot_planting import plant_feet

        pose = plant_feet(pose, 1.0 / float(frame_times[1] - frame_times[0])).pose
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
    feet = foot_measures.joint_foot_measures(r.joints, fps, _BODY_NAMES)
    jj = metrics.join_jerk(r.joints, fps, ctx["frame_positions"])
    core = r.window_joints[:, ctx["core"]]
    nov = metrics.novelty(core, ctx["train_core"], root_index=_ROOT)
    kin, geo = window_features(r.joints, times, ctx["grid"], ctx["bars"], fps)
    out = {
        "speed": float(metrics.joint_speed(r.joints, fps).mean()),
        "ba_fact": ba.fact, "ba_bailando": ba.bailando,
        "motion_beats_per_music_beat": ba.motion_beats_bailando.size / max(ba.num_music_beats, 1),
        "skating": fs.per_second, "contact_fraction": fs.contact_fraction,
        "planted_share": feet.planted_share, "planted_skating": feet.skating, "lower_toe_p5": feet.lower_toe_p5,
        "pfc": feet.pfc,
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
    ("planted_share", "planted share", "{:.2f}"),
    ("lower_toe_p5", "lower toe p5 (u)", "{:.2f}"),
    ("pfc", "PFC ↓", "{:.2f}"),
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
        "planted_height": foot_measures.PLANTED_HEIGHT, "planted_speed": foot_measures.PLANTED_SPEED,
        "pfc_clip_seconds": foot_measures.PFC_CLIP_SECONDS,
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
        if songs.get("structure"):
            from .structure_checks import structure_targets

            out += structure_targets(songs["structure"])
        out += _feet_targets(result, songs)
    return out


#: The lower toe's 5th-percentile height (MMD units) whole songs keep above.
MIN_LOWER_TOE_P5 = -0.25


def _feet_targets(result: EvaluationResult, songs: dict) -> list[dict]:
    """Whole songs' feet against the real dances over the folds: skating and PFC no more than theirs,
    the planted share within their range, the toes no deeper than :data:`MIN_LOWER_TOE_P5`."""
    rows = [r for r in songs["rows"] if "skating" in r]
    if not rows:
        return []
    real = {m: [method_stats(f, "real", m)[0] for f in result.folds] for m in ("skating", "planted_share", "pfc")}
    skating, pfc = float(np.nanmean(real["skating"])), float(np.nanmean(real["pfc"]))
    lo, hi = float(np.nanmin(real["planted_share"])), float(np.nanmax(real["planted_share"]))
    names = [r["song"] for r in rows]

    def listing(key):
        return ", ".join(f"{r['song']} {r[key]:.2f}" for r in rows)
    return [
        {"target": "whole songs skate no more than the real dances (report's skating)",
         "holds": all(r["skating"] <= skating for r in rows), "model": None, "other": skating, "folds": names,
         "detail": f"real dances {skating:.2f} u/s over the folds; " + listing("skating")},
        {"target": "whole songs' planted share within the real dances' range",
         "holds": all(lo <= r["planted_share"] <= hi for r in rows), "model": None, "other": None, "folds": names,
         "detail": f"real dances {lo:.2f}–{hi:.2f} over the folds; " + listing("planted_share")},
        {"target": f"whole songs' lower toe at its 5th percentile at least {MIN_LOWER_TOE_P5} u",
         "holds": all(r["lower_toe_p5"] >= MIN_LOWER_TOE_P5 for r in rows), "model": None, "other": None,
         "folds": names, "detail": listing("lower_toe_p5")},
        {"target": "whole songs' PFC no more than the real dances'",
         "holds": all(r["pfc"] <= pfc for r in rows), "model": None, "other": pfc, "folds": names,
         "detail": f"real dances {pfc:.2f} over the folds; " + listing("pfc")},
    ]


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


# ----------------------------------------------------------------------------- the report
