# SPDX-License-Identifier: GPL-3.0-or-later
"""How much energy any vocabulary of two or more of the training windows can keep (issue 8, target 1).

    PYTHONPATH=addon python training/energy_bound_probe.py [--manifest training/manifest.toml]

A vocabulary's generated window is its posterior mean, close to the plain mean of its
(registered) members.  For members whose steps Δ have equal energy, the mean of M of them keeps

    kept = (1 + (M − 1) · c̄) / M ≤ (1 + c_max) / 2,

c̄ the mean and c_max the largest cosine between two members' steps: a vocabulary keeps at most
what its best-agreeing *pair* keeps.  So each window i has a ceiling, b_i = the most any pair
(i, j) keeps, j any other window of the training set, j shifted by up to ±2·MAX_SHIFT_SAMPLES
grid samples against i (more than registration allows, so b_i errs high), plain mean (no
posterior smoothing, so b_i errs high again).  Weighted by size over vocabularies of ≥ 2,
energy kept is then at most about the mean of b_i over the windows in them.

Prints:

* the distribution of b_i over the training windows (copies of earlier windows set aside, as
  training does);
* chance: what pairs of windows from two *different* dances (moves that are not the same) keep,
  measured the same way: the bar ``vocabulary_energy.MIN_ENERGY_KEPT`` stands above;
* how many windows can be in vocabularies of ≥ 2 for the weighted figure to reach 0.6, 0.65,
  0.7 (the b_i taken best first: every other window left alone, a vocabulary generation
  never uses): a ceiling, since best partners overlap;
* what disjoint pairs keep, taken greedily best first (pairs that can exist together);
* the check of the ceiling on the model fitted as the bundled one is (hard EM, splits, pairs):
  per vocabulary of ≥ 2, its energy kept against the mean b_i of its members, and the
  weighted figures side by side.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))
sys.path.insert(0, str(ROOT / "training"))

#: Weighted energy kept over vocabularies of two or more windows, whose cost in windows left
#: alone is printed.
LEVELS = (0.6, 0.65, 0.7)


def pair_kept(z: np.ndarray, max_relative_shift: int) -> np.ndarray:
    """For ``z (N,S,d)`` standardised windows -> (N, N): for each pair (i, j), the most
    0.5 + ⟨Δ_i, Δ_j shifted r⟩ / (|Δ_i|² + |Δ_j|²) over relative shifts |r| ≤
    ``max_relative_shift`` grid samples (the diagonal −inf).

    A shift drops the steps that run past the window (the held edge does not move), so the
    shifted pair's true plain-mean energy kept is at most this."""
    from machinedancing.core.model.vocabulary_energy import plain_pair_kept

    n = z.shape[0]
    steps = np.diff(z, axis=1)                                     # (N, S-1, d)
    flat = steps.reshape(n, -1)
    best = np.full((n, n), -np.inf)
    for r in range(-max_relative_shift, max_relative_shift + 1):
        moved = np.zeros_like(steps)
        if r >= 0:
            moved[:, r:] = steps[:, :steps.shape[1] - r]
        else:
            moved[:, :r] = steps[:, -r:]
        best = np.maximum(best, plain_pair_kept(flat, moved.reshape(n, -1)))
    np.fill_diagonal(best, -np.inf)
    return best


def greedy_pairs(kept: np.ndarray) -> np.ndarray:
    """Disjoint pairs taken greedily, the pair keeping most first, from ``kept (N, N)``
    (:func:`pair_kept`) -> (⌊N/2⌋,) what each pair keeps, in the order taken: vocabularies
    of two that exist together, against the ceilings b_i that may all want one partner."""
    n = kept.shape[0]
    iu = np.triu_indices(n, 1)
    order = np.argsort(-kept[iu], kind="stable")
    free = np.ones(n, dtype=bool)
    out = []
    for a, b in zip(iu[0][order], iu[1][order]):
        if free[a] and free[b]:
            free[a] = free[b] = False
            out.append(kept[a, b])
    return np.array(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--manifest", default=str(ROOT / "training" / "manifest.toml"))
    args = ap.parse_args()

    from machinedancing.core import manifest as manifest_mod, pipeline
    from machinedancing.core.model import fitting
    from machinedancing.core.model.vocabulary_energy import MAX_SHIFT_SAMPLES, MIN_ENERGY_KEPT
    from machinedancing.core.model.windows import GRID_T
    import model_card

    t0 = time.perf_counter()
    settings = manifest_mod.load_training_set(args.manifest)
    dances = pipeline.prepare_training_set(args.manifest)
    model = fitting.fit_model(dances, GRID_T, n_vocab=settings.n_vocab, n_music=settings.n_music,
                              seed=settings.seed)
    z, labels, unique = model_card.training_windows(model, dances)
    z, labels = z[unique], labels[unique]
    dance_of = np.concatenate([np.full(d.pose_windows.shape[0], i) for i, d in enumerate(dances)])[unique]
    kept_pairs = pair_kept(z, 2 * MAX_SHIFT_SAMPLES)
    ceiling = kept_pairs.max(axis=1)
    print(f"{z.shape[0]} windows ({int(np.sum(~unique))} copies of others set aside); "
          f"fitted in {time.perf_counter() - t0:.0f} s")
    q = np.quantile(ceiling, [0.1, 0.25, 0.5, 0.75, 0.9])
    print("b_i (the most any pair with window i keeps): mean {:.3f}; quantiles 10/25/50/75/90 %: {}".format(
        float(ceiling.mean()), " / ".join(f"{x:.3f}" for x in q)))

    upper = np.triu(np.ones_like(kept_pairs, dtype=bool), 1)
    across = kept_pairs[upper & (dance_of[:, None] != dance_of[None, :])]
    print("chance: pairs of windows from two different dances keep, quantiles 50/90/95/99 %: "
          + " / ".join(f"{x:.3f}" for x in np.quantile(across, [0.5, 0.9, 0.95, 0.99]))
          + f" (MIN_ENERGY_KEPT = {MIN_ENERGY_KEPT})")
    best_first = np.sort(ceiling)[::-1]
    running = np.cumsum(best_first) / np.arange(1, best_first.size + 1)
    for level in LEVELS:
        n = int(np.sum(running >= level))
        print(f"  weighted ≥ {level:.2f} over vocabularies of ≥ 2 needs them to hold at most {n} windows "
              f"({n / z.shape[0]:.0%}); the other {z.shape[0] - n} left alone")

    pairs = greedy_pairs(kept_pairs)
    for share in (0.25, 0.5, 0.75, 1.0):
        n = max(1, int(round(share * pairs.size)))
        print(f"  disjoint pairs, best first: the best {n} ({2 * n} windows) keep {pairs[:n].mean():.3f} on mean")

    rows = model_card.vocabulary_rows(model, dances)
    summary = model_card.energy_summary(rows)
    multi = [r for r in rows if r["windows"] >= 2 and not r["still"]]
    member_ceiling = np.array([ceiling[labels == r["k"]].mean() for r in multi])
    kept = np.array([r["kept"] for r in multi])
    size = np.array([r["windows"] for r in multi], dtype=float)
    print(f"model fitted as the bundled one: K = {model.n_vocab}, {len(multi)} vocabularies of ≥ 2 "
          f"holding {int(size.sum())} windows, {summary['singletons']} single windows")
    print(f"  vocabularies keeping more than their members' mean b_i: {int(np.sum(kept > member_ceiling))} "
          f"of {len(multi)} (largest excess {float(np.max(kept - member_ceiling)):+.3f})")
    print(f"  weighted over ≥ 2: kept {summary['multi']:.3f}; ceiling (their members' mean b_i) "
          f"{float(np.sum(size * member_ceiling) / size.sum()):.3f}")
    print(f"  weighted over every vocabulary (single windows included): {summary['all']:.3f}; "
          f"single windows that move keep {summary['singles_kept']:.3f} on mean")
    return 0


if __name__ == "__main__":
    sys.exit(main())
