# SPDX-License-Identifier: GPL-3.0-or-later
"""The report's WAVEFILE time-split fold (issue 8, target 3: FID_k / FID_g against music retrieval),
with the two changes of its training set that were measured (docs/ARCHITECTURE.md, "The FID miss").

    PYTHONPATH=addon python training/fid_time_split_probe.py [--others] [--mirror] [--seeds N]

* ``--others``: the fold also trains on the unpaired dances of the manifest (what the bundled
  model trains on besides WAVEFILE); the held-out third stays out of training, and retrieval
  still has only WAVEFILE's first two thirds (the only training windows with music).
* ``--mirror``: every training dance's left ↔ right mirror image joins the fold's training
  (as further dances, danced to the same music; K is capped at a third of all of them).

Prints, per method, the fold's figures (mean over seeds, and FID per seed), how much of FID_g the
three absolute heights make (ankles, centre), FID_k per feature of seed 0, seed 0's FID split into
its mean and covariance terms with every feature's offset and spread, the vocabularies seed 0's
model dances, and seed 0's share of
model windows within ``COPY_DISTANCE`` of a *mirrored* training window (a mirrored copy).
Runs :func:`protocol.evaluate` on that one fold: seconds per seed instead of the report's minutes.
"""
import argparse
import time

import numpy as np

from machinedancing.core.evaluation import folds, metrics, protocol
from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES


def _other_side(name: str) -> str:
    return name.replace("左", "\0").replace("右", "左").replace("\0", "右")


_PARTNER = np.array([POSE_ROTATION_BONES.index(_other_side(n)) for n in POSE_ROTATION_BONES])


def mirror_pose(pose: np.ndarray) -> np.ndarray:
    """Poses (..., 79) mirrored through x = 0: centre x negated, 左 ↔ 右 rotations swapped, each
    (x, y, z, w) -> (x, -y, -z, w) (the reflection M R M, M = diag(-1, 1, 1); the standard
    skeleton's rest heads are symmetric, so its FK is the mirror image of the pose's)."""
    p = np.asarray(pose, dtype=float)
    out = p.copy()
    out[..., 0] = -p[..., 0]
    q = p[..., 3:].reshape(p.shape[:-1] + (len(POSE_ROTATION_BONES), 4))[..., _PARTNER, :]
    out[..., 3:] = (q * np.array([1.0, -1.0, -1.0, 1.0])).reshape(p.shape[:-1] + (-1,))
    return out


def mirrored(d: folds.EvalDance) -> folds.EvalDance:
    return folds.EvalDance(name=d.name + " (mirrored)", grid=d.grid, bars=d.bars,
                           pose_at=lambda t, f=d.pose_at: mirror_pose(f(t)),
                           pose_windows=mirror_pose(d.pose_windows), music_windows=d.music_windows,
                           info=dict(d.info))


def fid_terms(x: np.ndarray, r: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """FID of features ``x (N, F)`` against ``r (M, F)`` split as |Δμ|² + the covariance term:
    (mean term, covariance term, Δμ (F,), x's spread (F,)), every feature in units of r's
    spread (as ``metrics.feature_frechet_distance`` standardises them)."""
    mean, std = r.mean(axis=0), r.std(axis=0)
    std = np.maximum(std, np.maximum(0.01 * np.abs(mean), 1e-9))
    xs, rs = (x - mean) / std, (r - mean) / std
    delta = xs.mean(axis=0) - rs.mean(axis=0)
    mean_term = float(np.sum(delta ** 2))
    return mean_term, metrics.feature_frechet_distance(x, r) - mean_term, delta, xs.std(axis=0, ddof=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--others", action="store_true", help="also train on the unpaired dances")
    ap.add_argument("--mirror", action="store_true", help="also train on the mirror images")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--manifest", default="training/manifest.toml")
    a = ap.parse_args()
    dances = folds.load_dances(a.manifest)
    make_folds = folds.make_folds

    def time_split_only(ds, *, time_split=True, fraction=folds.TIME_SPLIT_FRACTION):
        out = [f for f in make_folds(ds, time_split=True, fraction=fraction) if f.kind == "time split"]
        if a.others:
            for f in out:
                f.train = list(f.train) + [d for d in ds if not d.has_music]
        return out
    protocol.make_folds = time_split_only
    extra = []

    def train_model(train, **kw):
        extra[:] = [mirrored(d) for d in train] if a.mirror else []
        return folds.default_train_model(list(train) + extra, **kw)

    t0 = time.perf_counter()
    r = protocol.evaluate(dances, seeds=a.seeds, n_vocab=150, n_music=5, train_model=train_model)
    for f in r.folds:
        print(f"{f['name']}: trained on {f['train']}{' + mirror images' if a.mirror else ''}; "
              f"K per seed {f['vocab_sizes']}; {time.perf_counter() - t0:.0f} s; {'; '.join(f['notes'])}")
        cols = ("fid_k", "fid_g", "copies", "novelty", "speed", "diversity", "ba_bailando")
        print(f"  {'method':14s} " + " ".join(f"{c:>11s}" for c in cols) + "  jerk ratio  FID_k / FID_g per seed")
        for key in ("model", "model_sampled", "retrieval", "cut_and_paste", "real"):
            if key not in f["methods"]:
                continue
            runs = f["methods"][key]["runs"]
            ratio = (protocol.method_stats(f, key, "jerk_joins")[0] / protocol.method_stats(f, key, "jerk_inside")[0])
            print(f"  {key:14s} " + " ".join(f"{protocol.method_stats(f, key, c)[0]:11.3f}" for c in cols)
                  + f"  {ratio:10.2f}  {[round(x['fid_k'], 1) for x in runs]} / {[round(x['fid_g'], 1) for x in runs]}")
        fold = r.examples["_folds"][f["name"]]
        ex = r.examples[f["name"]]
        target = fold.target
        times = protocol.frame_times_of(target, 30.0)
        rk, rg = protocol.window_features(ex["real"].joints, times, target.grid, target.bars, 30.0)
        heights = [metrics.GEOMETRIC_FEATURES.index(n) for n in
                   ("left ankle height", "right ankle height", "centre height")]
        rest = [i for i in range(rg.shape[1]) if i not in heights]
        kin_names = [f"{j}:{q}" for j in metrics.KINETIC_JOINTS for q in ("h", "v", "a")]
        print("  seed 0: FID_g = all 12 features | the 9 without the absolute heights | the 3 heights alone; "
              "FID_k per kinetic feature alone")
        for key in ("model", "retrieval", "cut_and_paste"):
            k_, g_ = protocol.window_features(ex[key].joints, times, target.grid, target.bars, 30.0)
            fid = metrics.feature_frechet_distance
            print(f"    {key:14s} FID_g {fid(g_, rg):6.1f} | {fid(g_[:, rest], rg[:, rest]):6.1f} | "
                  f"{fid(g_[:, heights], rg[:, heights]):6.1f};  FID_k {fid(k_, rk):6.1f}: "
                  + " ".join(f"{n}={fid(k_[:, [i]], rk[:, [i]]):.1f}" for i, n in enumerate(kin_names)))
        print("  seed 0: FID = mean term + covariance term; per feature Δμ / spread (units of the real third's spread)")
        for key in ("model", "retrieval"):
            k_, g_ = protocol.window_features(ex[key].joints, times, target.grid, target.bars, 30.0)
            for space, x, ref, names in (("k", k_, rk, kin_names), ("g", g_, rg, metrics.GEOMETRIC_FEATURES)):
                mean_term, cov_term, delta, spread = fid_terms(x, ref)
                print(f"    {key:10s} FID_{space} {mean_term:5.1f} + {cov_term:5.1f}: "
                      + " ".join(f"{n}={d:+.2f}/{sd:.2f}" for n, d, sd in zip(names, delta, spread)))
        if "model" in ex and ex["model"].labels is not None:
            path = np.asarray(ex["model"].labels).tolist()
            print(f"  seed 0: the model's vocabularies per bar {path} ({len(set(path))} distinct)")
        if extra:
            core = protocol.core_mask()
            mj = np.concatenate([metrics.pose_body_joints(d.pose_windows)[:, core] for d in extra])
            nov = metrics.novelty(ex["model"].window_joints[:, core], mj)
            print(f"  seed 0: model windows within {metrics.COPY_DISTANCE} u of a mirrored training window: "
                  f"{np.mean(nov < metrics.COPY_DISTANCE):.1%} (nearest {nov.min():.3f} u)")


if __name__ == "__main__":
    main()
