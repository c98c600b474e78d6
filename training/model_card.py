# SPDX-License-Identifier: GPL-3.0-or-later
"""Write addon/machinedancing/models/MODEL_CARD.md for the bundled model (run by ``build.py train``).

    python training/model_card.py [--model addon/machinedancing/models/default.npz]
                                  [--manifest training/manifest.toml] [--folds 3] [--music-dir DIR]
                                  [-o MODEL_CARD.md]

Figures (all recomputed here, from ../shared/data through the manifest):

- the vocabularies: refitted from the manifest with the model's settings (the same
  data, K and seed give the same model; the check is printed), each vocabulary's
  size, θ and the energy its posterior-mean window keeps of its members'
  (``energy.energy_kept``, on the standardised windows the GP saw);
- the starting K of hard EM compared by held-out predictive density and energy kept
  (``pipeline.held_out_evaluation`` over ``folds`` contiguous blocks of every dance);
- whole songs (``song_checks``): the dance the model generates on the songs of
  ``--music-dir`` (default ../shared/data/music, when present), the manifest's song
  and two synthesised songs: speed against the training dances', beat alignment
  against half-beat-shifted beats, copies.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "addon"))

#: Starting K of hard EM compared on held-out data (with the manifest's own).
K_CANDIDATES = (50, 100, 150)
#: A vocabulary whose members hardly move (mean window energy below this, standardised
#: units per step) is "still": its energy kept is 0 / 0 and is not judged.
STILL_ENERGY = 0.05


def training_windows(model, dances) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The training windows as a freshly fitted ``model`` clustered them: (standardised windows
    (N, S, d), each one's vocabulary (N,), whether it is no copy of an earlier window (N,) bool:
    the copies are seen once by the vocabularies, ``fitting.first_copies``)."""
    from machinedancing.core.model import fitting, standardization

    poses = np.concatenate([d.pose_windows for d in dances]).astype(float)
    z = model.pose_standardizer.transform(standardization.align_pose_windows(poses, model.quat_reference))
    original = fitting.first_copies(z, fitting.DUPLICATE_MSE)
    return z, np.concatenate(model.training_labels.vocab), original == np.arange(original.size)


def vocabulary_rows(model, dances) -> list[dict]:
    """Per vocabulary of a freshly fitted ``model``: size, θ, energy kept, generated."""
    from machinedancing.core.model import energy

    z, labels, unique = training_windows(model, dances)
    posts = model.vocab.posteriors(model.grid_t)
    rows = []
    for k in range(model.n_vocab):
        members = z[unique & (labels == k)]
        members_energy = float(np.mean(energy.window_energy(members)))
        noise, lam, amp = np.exp(model.vocab.theta[k])
        kept = energy.energy_kept(posts[k].mean_window_posterior(), members)
        rows.append({"k": k, "windows": int(members.shape[0]), "labelled": int(np.sum(labels == k)),
                     "noise": float(noise), "lengthscale": float(1.0 / math.sqrt(lam)), "amplitude": float(amp),
                     "members_energy": members_energy, "kept": kept, "still": members_energy < STILL_ENERGY,
                     "generated": bool(model.vocab.generated[k])})
    return rows


def energy_summary(rows) -> dict:
    def weighted(sel):
        w = np.array([r["windows"] for r in sel], dtype=float)
        return float(np.sum(w * np.array([r["kept"] for r in sel])) / w.sum()) if sel else float("nan")
    judged = [r for r in rows if not r["still"]]
    multi = [r for r in judged if r["windows"] >= 2]
    gen = [r for r in judged if r["generated"]]
    return {"all": weighted(judged), "multi": weighted(multi), "generated": weighted(gen),
            "min_multi": min((r["kept"] for r in multi), default=float("nan")),
            "min_all": min((r["kept"] for r in judged), default=float("nan")),
            "below_half": sum(r["kept"] < 0.5 for r in multi), "multi_count": len(multi),
            "singletons": sum(r["windows"] == 1 for r in rows), "still": sum(r["still"] for r in rows),
            "singles_kept": float(np.mean([r["kept"] for r in judged if r["windows"] == 1] or [np.nan])),
            "generated_count": sum(r["generated"] for r in rows)}


def k_comparison(dances, k_values, n_music, seed, folds, say) -> dict:
    """{K0: held-out figures + energy summary of the model fitted on everything at K0}."""
    from machinedancing.core.model import fitting
    from machinedancing.core import pipeline
    from machinedancing.core.model.windows import GRID_T

    out = {}
    for i, k in enumerate(k_values):
        def sub(f, m="", i=i, k=k):
            say((i + f) / len(k_values), f"K0 = {k}: {m}")
        held = pipeline.held_out_evaluation(dances, folds=folds, n_vocab=k, n_music=n_music, seed=seed,
                                            progress=lambda f, m="": sub(0.8 * f, m))
        fitted = fitting.fit_model(dances, GRID_T, n_vocab=k, n_music=n_music, seed=seed)
        sub(1.0, "energy")
        out[k] = dict(held, K=fitted.n_vocab, **energy_summary(vocabulary_rows(fitted, dances)))
    return out


def whole_songs(model, manifest_path: Path, music_dir: Path | None, work: Path) -> dict:
    """``song_checks`` of the model on the songs of ``music_dir`` (if any), the manifest's and two
    synthesised songs."""
    from machinedancing.core.evaluation import folds
    from machinedancing.core.evaluation.song_checks import whole_song_checks

    dances = folds.load_dances(manifest_path)
    dirs = [music_dir] if music_dir is not None and music_dir.is_dir() else []
    return whole_song_checks(dances, manifest_path, dirs, work, model, lambda f, m="": None, structure=False)


def _pairs_text(training: dict) -> str:
    """What the card says of the pairs of single windows (models from before them say nothing)."""
    pairs = training.get("single_window_pairs")
    if pairs is None:
        return ""
    return f", then {pairs} pairs of the windows left alone that keep as much together"


def _noise_text(vocabularies: dict) -> str:
    """The σ² the card states: a range, or one value when the bound fixes it."""
    lo, hi = vocabularies.get("noise_var_bounds", ["?", "?"])
    text = f"σ² = {lo:g} (fixed at the floor, not fitted)" if lo == hi else f"σ² ∈ [{lo}, {hi}]"
    music = vocabularies.get("music_noise_var_bounds")
    return text + (f" (music clusters: σ² ∈ [{music[0]:g}, {music[1]:g}])" if music else "")


def card_text(model, rows, summary, comparison, songs, folds, seconds) -> str:
    m = model.metadata
    tr = m["training"]
    dances = "\n".join(f"| {d['name']} | {d['windows']} | {d['music_windows']} | {d.get('grid', '')} | "
                       f"{d.get('tempo_bpm', '')} |" for d in tr["dances"])
    f3 = lambda x: f"{x:.3f}"
    ktable = "\n".join(
        f"| {k}{' (bundled)' if k == tr.get('n_vocab_requested') else ''} | {c['K']} | {c['generated_count']} | "
        f"{c['singletons']} | {f3(c['multi'])} | {f3(c['generated'])} | {f3(c['min_multi'])} | "
        f"{f3(c['mixture_per_element'])} | {f3(c.get('viterbi_per_element', float('nan')))} | "
        f"{100 * c.get('viterbi_rank', float('nan')):.0f} % |" for k, c in sorted(comparison.items()))
    vtable = "\n".join(
        f"| {r['k']} | {r['windows']} | {r['labelled']} | {'yes' if r['generated'] else 'no'} | "
        f"{r['noise']:.4f} | {r['lengthscale']:.3f} | {r['amplitude']:.3f} | {r['members_energy']:.2f} | "
        + ("still |" if r["still"] else f"{r['kept']:.2f} |") for r in rows)
    song_lines = ""
    if songs:
        from machinedancing.core.evaluation.song_checks import markdown_section
        song_lines = "\n".join(markdown_section(songs["rows"], songs["speeds"],
                                                credit="The four songs of ../shared/data/music are by Muldjord "
                                                       "(CC BY-SA 3.0), not part of this repository."))
    gen = m.get("generation", {})
    voc = m.get("vocabularies", {})
    return f"""# MachineDancing bundled model (`default.npz`)

**Non-commercial use only.** This model was trained on MikuMikuDance dances and a song
whose authors allow non-commercial use; the model and every dance generated with it
inherit that condition (details under *Data and terms*).

## What it is

The Fukayama & Goto "MachineDancing" model (GP dance vocabularies, a mixture-GP music
emission, an HMM over vocabularies; `docs/ARCHITECTURE.md` says what was changed and
why), file format version {m['format_version']}, created {m['created_utc']}.

- dance vocabularies **K = {model.n_vocab}**: hard EM from K = {tr.get('n_vocab_requested')} (the manifest's
  `n_vocab`, chosen below), then every vocabulary whose mean window kept less than
  {voc.get('min_energy_kept', 0.5):g} of its members' energy split by motion ({tr.get('energy_splits')} splits){_pairs_text(tr)}; generation uses
  **{summary['generated_count']}** of them (vocabularies of two or more windows whose mean is not a copy of a member)
- music clusters **Kz = {model.n_music}**; seed {tr['seed']}
- GP per vocabulary: k = 1 + a² exp(−λ/2 Δt²) + σ² δ, {_noise_text(voc)};
  members registered in time (up to 1/16 bar); {tr.get('duplicate_windows')} windows that copy another window
  (pasted choreography) seen once
- generation: Viterbi with a vocabulary used in the last {gen.get('no_repeat_bars')} bars costing
  {gen.get('repeat_cost')} nats; the dance's mean speed kept within ±20 % of the training windows'
  ({tr.get('mean_speed_units_per_second')} u/s) at the song's tempo
- windows: 1.5 bars on normalised time, {m['window']['grid_size']} grid samples; poses: センター position + 19
  local rotations of the standard MMD (Ver2) skeleton; music: MFCC(16) + ΔMFCC(16)
- size: {(ROOT / 'addon/machinedancing/models/default.npz').stat().st_size / 1024:.0f} KiB

## Training

`python build.py train` (= `python -m machinedancing train training/manifest.toml -o
addon/machinedancing/models/default.npz`, then this card). Training took
**{tr.get('total_seconds', tr['training_seconds'])} s** on the 2-core build machine
({tr.get('preparation_seconds', '?')} s reading and baking the dances; the rest clustering).

| dance | windows | with music | beat grid | tempo (BPM) |
|---|---|---|---|---|
{dances}

Only WAVEFILE has its song, so P(z | v) is learnt from its {tr['music_windows']} bars.

## Energy kept

A vocabulary's generated window is its GP posterior mean; its *energy kept* is the energy
(mean squared step between grid samples, summed over the standardised dimensions) of that
window over its members' mean energy. Over the {summary['multi_count']} vocabularies of two or more
windows that move (`{summary['still']}` vocabularies of windows that hardly move are left out: 0 / 0):

- weighted by size: **{summary['multi']:.2f}**; over the vocabularies generation uses: **{summary['generated']:.2f}**;
  over every vocabulary including the {summary['singletons']} of one window (never generated: their
  posterior mean keeps {summary['singles_kept']:.2f} of their window's energy on mean): **{summary['all']:.2f}**
- lowest: **{summary['min_multi']:.2f}** ({summary['below_half']} below 0.5; every vocabulary of two or more must keep
  {voc.get('min_energy_kept', 0.5):g}); over every vocabulary that moves, single windows included: **{summary['min_all']:.2f}**

The old bundled model (K = 20, unit amplitude, σ² up to 10) kept 0.066 weighted. Two windows
whose moves are unrelated keep about half when averaged, and a vocabulary keeps at most about
what its best-agreeing pair of members keeps: half the windows of these dances have no partner
keeping more than 0.65 (`training/energy_bound_probe.py` measures that ceiling), so vocabularies of
several different windows cannot keep much more, and the more windows must share vocabularies
(so that generation has moves to choose from) the lower the figure over two or more. The table
of every vocabulary is at the end of this card.

## Choice of the starting K

{folds}-fold cross-validation over contiguous blocks of every dance (the windows next to a
held-out block are left out of training); log densities per grid sample and dimension of
standardised poses. Energy figures from the model fitted on all windows at that K.

| K0 | K after splits | generated | single windows | energy kept (≥ 2) | energy kept (generated) | lowest | held-out mixture density | WAVEFILE: density given Viterbi's pick | Viterbi beats |
|---|---|---|---|---|---|---|---|---|---|
{ktable}

(The noise bound makes every vocabulary sure of its move, so the held-out densities are low
in absolute terms: a held-out window unlike any vocabulary scores its distance / σ².)

{song_lines}

This card's figures took {seconds:.0f} s to compute (`python training/model_card.py`).

## Data and terms

Trained from `../shared/data/mmd` (not part of the add-on; never redistributed with it):

- dances by **hino**: WAVEFILE (`wavefile_v2.vmd`), galaxias! (`galaxias_miku_v2.vmd`),
  XYZの魔法 (`magic_of_xyz.vmd`), 好き！雪！本気マジック (`suki_yuki_maji_magic.vmd`).
  Their readmes: modification and redistribution are free; for commercial use ask the
  author first; 好き！雪！本気マジック allows non-commercial modification and redistribution only.
- **Kiss me 愛してる** (`kiss_me_aishiteru_L.vmd`, ボカペラP): free to use without troubling the
  original artists; **Spring Shower** (`SpringShowerL.vmd`): free to use and modify.
- song: **WAVEFILE (short ver.) by LamazeP** (`wavefile_short.mp3`): no commercial use of
  his works without contacting him.

Anything trained from these files inherits the non-commercial condition. This model and
the dances it generates are for **non-commercial use**; commercial use needs the authors'
permission. The terms are also stored in the model file (`python -m machinedancing info`):

> {model.data_terms}

The CMU salsa captures (`../shared/data/mocap`, 28 takes, free for research and commercial
use) are **not** in this model. Trained with them (this manifest plus the 28 takes of
`training/manifest_salsa.toml`, measured 2026-12-17): 843 windows, K = 590 (117 generated),
**129 s** of training (the target is < 60 s); energy kept by the vocabularies of two or more
0.60 (without: 0.63), by the generated ones 0.58; on the whole songs above the dance moves at
1.32 / 1.30 / 1.43 / 1.35 / 1.00 / 1.03 / 1.06× the six MMD dances' mean (armygeddon, chaos_god,
internal_degeneration, mutilated_mime, WAVEFILE, 100 and 150 BPM; three outside 0.7–1.3×: salsa
is danced faster, and raises the speed the dance is kept to), beat ratios 0.82–2.07 (without:
0.75–1.62), no copies. More material, but a slower, less coherent model that strays from MMD
dances' speed: salsa stays out until its windows can be weighed against the MMD ones.

## Limitations

- One paired song: the music → vocabulary link is learnt from 47 bars of one song; for music
  unlike WAVEFILE every bar tends to fall into one music cluster, and the dance's order then
  follows the HMM's transitions and the variety cost.
- Beat grids of the dances without audio are estimated from the motion; 4/4 throughout.
- A vocabulary's motion is the posterior mean of a few windows: it keeps what they share.
- Generated dances are FK only (IK switched off); feet are not pinned to the floor.

## Every vocabulary

Windows: the unique windows the GP saw (labelled: with the copies of pasted choreography);
σ² noise, lengthscale in bars, a² signal variance; members' energy in standardised units per step.

<details><summary>{model.n_vocab} vocabularies</summary>

| v | windows | labelled | generated | σ² | lengthscale | a² | members' energy | energy kept |
|---|---|---|---|---|---|---|---|---|
{vtable}

</details>
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "addon" / "machinedancing" / "models" / "default.npz"))
    ap.add_argument("--manifest", default=str(ROOT / "training" / "manifest.toml"))
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--music-dir", type=Path, default=ROOT.parent / "shared" / "data" / "music")
    ap.add_argument("-o", "--output", default=str(ROOT / "addon" / "machinedancing" / "models" / "MODEL_CARD.md"))
    args = ap.parse_args()

    from machinedancing.core import fileio, pipeline
    from machinedancing.core.model import fitting, model_file
    from machinedancing.core.model.windows import GRID_T

    t0 = time.perf_counter()
    model = model_file.load_model(args.model)

    def say(f, m=""):
        print(f"\r[card] {100 * f:3.0f}% {m[:70]:<70}", end="", file=sys.stderr, flush=True)
    dances = pipeline.prepare_training_set(args.manifest, progress=lambda f, m="": say(0.05 * f, m))
    tr = model.metadata["training"]
    seed, k0 = int(tr["seed"]), tr.get("n_vocab_requested")
    say(0.05, "refitting the vocabularies")
    fitted = fitting.fit_model(dances, GRID_T, n_vocab=k0, n_music=model.n_music, seed=seed)
    same = fitted.n_vocab == model.n_vocab and np.allclose(fitted.vocab.theta, model.vocab.theta, atol=1e-6)
    print(f"\n[card] refitted model {'matches' if same else 'DIFFERS FROM'} {args.model}", file=sys.stderr)
    rows = vocabulary_rows(fitted, dances)
    summary = energy_summary(rows)
    comparison = k_comparison(dances, sorted(set(K_CANDIDATES) | {k0}), model.n_music, seed, args.folds,
                              lambda f, m="": say(0.1 + 0.75 * f, m))
    say(0.9, "whole songs")
    music = args.music_dir if args.music_dir.is_dir() else None
    songs = whole_songs(model, Path(args.manifest), music, ROOT / "out" / "model_card")
    print(file=sys.stderr)
    text = card_text(model, rows, summary, comparison, songs, args.folds, time.perf_counter() - t0)
    fileio.write_bytes_atomic(args.output, text.encode("utf-8"))
    print(f"{args.output}: written ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
