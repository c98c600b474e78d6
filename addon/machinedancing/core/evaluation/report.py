# SPDX-License-Identifier: GPL-3.0-or-later
"""The evaluation report: ``report.md`` (tables per fold and overall, targets, how each
measure is taken), its figures and ``results.json``, written atomically."""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .figures import figure_filmstrip, figure_speed_vs_beats, figure_vocabulary_timeline
from .protocol import METRIC_COLUMNS, EvaluationResult, check_targets, frame_times_of, method_stats, overall
from ..fileio import atomic_output, write_text_atomic

__all__ = ["write_report"]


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
        if songs.get("structure"):
            from .structure_checks import markdown_section as structure_section

            lines += structure_section(songs["structure"])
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
              f"slower than {s['contact_speed']} u/s), horizontal distance slid per second, mean over the four points. "
              "The model's dance is planted as `generate` plants it (foot_planting.py); the baselines and the real "
              "dance are measured as they are.",
              f"- Planted share: the share of (sole point, frame step) pairs within {s.get('planted_height', 0.3)} u of "
              f"the point's own floor level (its 5th-percentile height) and slower than {s.get('planted_speed', 5.0)} "
              "u/s. Lower toe p5: the 5th percentile of the lower toe's height (u; below 0 the toes dip through the "
              "floor). PFC: EDGE's physical foot contact score (Tseng et al. 2023, eval/eval_pfc.py) on "
              f"{s.get('pfc_clip_seconds', 5.0):g}-second clips: the centre's acceleration (its upward part clamped at 0) "
              "as a share of the clip's largest, times each foot's slower point's horizontal step per frame (metres) "
              "for both feet, mean × 10,000 (1.33 for AIST++'s real dances in SMPL; our sole points are not SMPL's).",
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
    write_text_atomic(report, text)
    from ..model.generation import _json_default  # the model file's JSON rules (numpy scalars, arrays, paths)

    saved = result.to_json()
    if songs:
        saved["whole_songs"] = songs
    write_text_atomic(outdir / "results.json",
                      json.dumps(saved, indent=1, ensure_ascii=False, default=_json_default) + "\n")
    return report
