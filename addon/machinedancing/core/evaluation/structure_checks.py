# SPDX-License-Identifier: GPL-3.0-or-later
"""Whole songs: does the music direct the dance? The report's structure section (issue 20).

For songs with their reference beats, and for each method that applies:

* **model**: the dance the model generates on the song's beats (``pipeline.generate_dance``, with any
  generation options given);
* **random cut-and-paste** and **music retrieval** (:mod:`.baselines`) of the training dances'
  windows onto the song's bars (song k of the list draws with seed + k, so two songs get two draws;
  retrieval searches the dances with a song);
* **real dance**: a training dance on its own song (its motion over the song, as MMD plays it).

Measured (:mod:`.structure_measures`): the repeat AUC and the strongest repeat's percentile, the
loudness–speed Spearman correlation and, for the model, the emission's and transitions' advantages along
its path; across every two songs the twins and the shared consecutive pairs; and the replaced-music probe
(:mod:`.music_replacement`, "another song" = the next song of the list; not for random cut-and-paste,
which does not listen: 100 % of its pairs kept, 0 % of its bars changed, by construction).

:func:`structure_checks` gives a plain dict (saved in results.json); :func:`markdown_section` and
:func:`structure_targets` make the report's section and targets of it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import baselines, music_replacement as mr, structure_measures as sm

__all__ = ["METHOD_LABELS", "MAX_TWINS", "MIN_REPEAT_AUC", "MAX_STRONGEST_PERCENTILE", "MIN_CONSTANT_CHANGE",
           "structure_checks", "markdown_section", "structure_targets", "real_dance_joints"]

METHOD_LABELS = {"model": "model", "cut_and_paste": "random cut-and-paste", "retrieval": "music retrieval",
                 "real": "real dance"}
#: Issue 20's targets: repeat AUC and the strongest repeat's percentile on every real song ...
MIN_REPEAT_AUC = 0.75
MAX_STRONGEST_PERCENTILE = 10.0
#: ... twins over every two songs, and the share of bars constant music changes.
MAX_TWINS = 0.20
MIN_CONSTANT_CHANGE = 0.5


def real_dance_joints(dance, duration: float) -> sm.DanceJoints:
    """A training dance (``folds.EvalDance``) at 30 fps over its motion inside its song [0, duration]."""
    from .protocol import frame_times_of

    if dance.span is not None:
        lo, hi = max(0.0, dance.span[0]), min(float(duration), dance.span[1])
        times = np.arange(np.ceil(lo * 30.0 - 1e-9), np.floor(hi * 30.0 + 1e-9) + 1) / 30.0
    else:
        times = frame_times_of(dance, 30.0)
    return sm.DanceJoints.from_pose(dance.pose_at(times), times)


def structure_checks(cases, model=None, *, dances=(), generated: dict | None = None, options: dict | None = None,
                     baselines_too: bool = True, replace: bool = True, seed: int = 0, progress=None) -> dict:
    """The structure measures of the module doc on ``cases`` (``song_checks.SongCase``: name, audio, beats).

    Args:
        model: a Model, a model file, or None (the bundled model).
        dances: the training dances (``folds.EvalDance``) for the baselines and the real dances (none: the
            model alone); ``baselines_too`` False: the real dances only.
        generated: {case name: GeneratedDance} already generated (on the case's beats, with ``options``).
        options: generation options for ``generate_dance`` / ``dance_for_samples``.
        replace: run the replaced-music probe.

    Returns:
        ``{"songs": [...], "options": {...}, "rows": [per song and method: "song", "method", "bars",
        "repeat_auc", "strongest_repeat_percentile", "loudness_speed_spearman", ...], "across": {method:
        {"twins": (S, S), "pairs": (S, S) lists, nan on the diagonal}}, "replaced": {method: {song:
        {replacement: {"pairs_kept", "bars_changed"}}}}}``.
    """
    from ..music import audio, beats
    from ..model.windows import feature_windows
    from ..pipeline import generate_dance, resolve_model

    progress = progress or (lambda f, m="": None)
    model = resolve_model(model)
    options = dict(options or {})
    sources = [d.source() for d in dances] if baselines_too else []
    retrieve = sources if any(s.music_windows is not None for s in sources) else []
    songs, rows, windows, labels = [], [], {}, {}
    for k, case in enumerate(cases):
        progress(0.5 * k / max(len(cases), 1), f"{case.name}: structure")
        y, _ = audio.load_audio(case.audio)
        grid = beats.read_beats_file(case.beats)
        music = mr.song_music(case.name, y, grid)
        dance = (generated or {}).get(case.name)
        if dance is None:
            dance = generate_dance(case.audio, beats=grid, model=model, **options)
        methods = {"model": (sm.DanceJoints.of_generated(dance), dance.vocab)}
        if sources:
            choices = baselines.random_choices(sources, dance.bars.size, seed=seed + k)
            methods["cut_and_paste"] = (choices, choices)
        if retrieve:
            choices = baselines.retrieval_choices(retrieve, feature_windows(music.features, grid, dance.bars))
            methods["retrieval"] = (choices, choices)
        for key, (motion, lab) in methods.items():
            if not isinstance(motion, sm.DanceJoints):           # a baseline's choices: paste them
                motion = sm.DanceJoints.from_pose(baselines.paste_windows(sources, motion, grid, dance.bars,
                                                                          dance.times), dance.times)
            sd = sm.song_dance(case.name, motion, grid, music.bar_music, music.duration, labels=lab)
            row = dict(sm.structure_row(sd), song=case.name, method=key)
            if key == "model" and dance.emission is not None:
                row["emission_advantage"], row["transition_advantage"] = sm.path_advantages(
                    dance.vocab, dance.emission, model.tables.log_transition, model.generated_vocabularies)
            rows.append(row)
            windows.setdefault(key, []).append(sd.windows)
            labels.setdefault(key, []).append(np.asarray(lab))
        for d in dances:
            if d.has_music and d.info.get("audio") == Path(case.audio).name:
                sd = sm.song_dance(case.name, real_dance_joints(d, music.duration), d.grid, music.bar_music, music.duration)
                rows.append(dict(sm.structure_row(sd), song=case.name, method="real", dance=d.name))
        songs.append((case, music, labels))
    names = [c.name for c, _, _ in songs]
    across = {}
    for key, ws in windows.items():
        n = len(ws)
        twins, pairs = np.full((n, n), np.nan), np.full((n, n), np.nan)
        for i in range(n):
            for j in range(n):
                if i != j:
                    twins[i, j] = sm.twin_share(ws[i], ws[j])
                    pairs[i, j] = sm.shared_pair_share(labels[key][i], labels[key][j])
        across[key] = {"twins": twins.tolist(), "pairs": pairs.tolist()}
    replaced: dict = {}
    if replace:
        listeners = {"model": mr.model_listener(model, options)}
        if retrieve:
            listeners["retrieval"] = mr.retrieval_listener(retrieve)
        for k, (case, music, lab) in enumerate(songs):
            progress(0.5 + 0.5 * k / len(songs), f"{case.name}: replaced music")
            other = songs[(k + 1) % len(songs)][1] if len(songs) > 1 else None
            new_music = mr.replacements(music, other, seed=seed)
            for key, listen in listeners.items():
                replaced.setdefault(key, {})[case.name] = mr.probe(listen, music, other, original=lab[key][k],
                                                                   replaced=new_music)
    progress(1.0, "structure done")
    return {"songs": names, "options": options, "rows": rows, "across": across, "replaced": replaced}


def _f(x, fmt="{:.2f}") -> str:
    return "—" if x is None or not np.isfinite(x) else fmt.format(x)


def _spread(values, fmt="{:.0%}") -> str:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    return "—" if v.size == 0 else f"{fmt.format(v.min())}–{fmt.format(v.max())} (median {fmt.format(np.median(v))})"


def _off_diagonal(matrix) -> np.ndarray:
    m = np.asarray(matrix, dtype=float)
    return m[~np.eye(m.shape[0], dtype=bool)] if m.size else np.zeros(0)


def markdown_section(structure: dict) -> list[str]:
    """The report's structure section: one table per kind of figure (``structure`` from :func:`structure_checks`)."""
    s = structure
    options = ", ".join(f"{k} = {v!r}" for k, v in s.get("options", {}).items())
    lines = ["## Structure: does the music direct the dance?", "",
             "Per song (its reference beats), bars wholly inside the song and the dance. Music per bar: chroma "
             "and MFCC 1–13 per beat; the music distance of two 4-bar blocks is the mean over their bars of the "
             "chroma cosine distance and the MFCC distance, each over its median. Dance distance: the body "
             "joints as MMD plays them, 32 samples per bar, each bar centred horizontally (mean joint distance, "
             "u). Repeat pairs: the 5 % most similar music block pairs at lags ≥ 4 bars; **repeat AUC**: the "
             "chance that a repeat pair is danced more alike than a pair of the least similar half (0.5 = no "
             "link); **strongest repeat**: the % of block pairs danced more alike than the most similar music "
             "pair (low = its repeat is danced alike); **ρ**: Spearman's correlation over bars of loudness and "
             "upper-body speed. Emission / transition: the chosen vocabulary's advantage per bar over the mean "
             "of the other allowed ones (nats). Baselines paste training windows onto the song's bars (song k of "
             "the list: seed k); retrieval searches the dances with a song (on that dance's own song it finds its own windows)."
             + (f" Generation options: {options}." if options else ""), "",
             "| song | method | bars | repeat AUC | strongest repeat | ρ loudness–speed | emission + | transition + |",
             "|---|---|---|---|---|---|---|---|"]
    for r in s["rows"]:
        label = METHOD_LABELS[r["method"]] + (f" ({r['dance']})" if r["method"] == "real" else "")
        lines.append(f"| {r['song']} | {label} | {r['bars']} | {_f(r['repeat_auc'])} | "
                     f"{_f(r['strongest_repeat_percentile'], '{:.1f} %')} | {_f(r['loudness_speed_spearman'])} | "
                     f"{_f(r.get('emission_advantage'))} | {_f(r.get('transition_advantage'))} |")
    lines += ["", f"Across the {len(s['songs'])} songs ({', '.join(s['songs'])}), every ordered pair: **twins**, the "
              f"share of one dance's bars with a bar under {sm.TWIN_DISTANCE} u in the other's; **shared pairs**, "
              "the share of its consecutive pairs of choices (vocabularies; pasted windows) the other also has.", "",
              "| method | twins | shared pairs |", "|---|---|---|"]
    for key, a in s["across"].items():
        lines.append(f"| {METHOD_LABELS[key]} | {_spread(_off_diagonal(a['twins']))} | "
                     f"{_spread(_off_diagonal(a['pairs']))} |")
    if s.get("replaced"):
        lines += ["", "Replaced music (the song's grid kept): reversed audio, its bars shuffled, the next song's "
                  "bars stretched onto its bars, constant features (the mean MFCC frame, ΔMFCC 0). Each cell: "
                  "pairs kept (the share of the dance's consecutive pairs the new dance also has) / bars changed. "
                  "A method that does not listen keeps 100 % / 0 % (random cut-and-paste, not shown).", "",
                  "| song | method | " + " | ".join(mr.REPLACEMENTS) + " |", "|---|---|" + "---|" * len(mr.REPLACEMENTS)]
        for key, per_song in s["replaced"].items():
            for song, res in per_song.items():
                cells = [f"{_f(res[r]['pairs_kept'], '{:.0%}')} / {_f(res[r]['bars_changed'], '{:.0%}')}"
                         if r in res else "—" for r in mr.REPLACEMENTS]
                lines.append(f"| {song} | {METHOD_LABELS[key]} | " + " | ".join(cells) + " |")
    return lines + [""]


def structure_targets(structure: dict) -> list[dict]:
    """Issue 20's targets on the model's figures, each ``{"target", "holds", "model", "other", "folds", "detail"}``."""
    rows = [r for r in structure["rows"] if r["method"] == "model"]
    songs = [r["song"] for r in rows]
    real = [r for r in structure["rows"] if r["method"] == "real"]
    ok = [r for r in rows if r["repeat_auc"] >= MIN_REPEAT_AUC
          and r["strongest_repeat_percentile"] <= MAX_STRONGEST_PERCENTILE]
    out = [{"target": f"repeats danced alike: repeat AUC ≥ {MIN_REPEAT_AUC} and the strongest repeat within the "
                      f"lowest {MAX_STRONGEST_PERCENTILE:g} % on every song",
            "holds": bool(rows) and len(ok) == len(rows), "model": None, "other": None, "folds": songs,
            "detail": f"{len(ok)} of {len(rows)} songs: " + ", ".join(
                f"{r['song']} {_f(r['repeat_auc'])} / {_f(r['strongest_repeat_percentile'], '{:.0f} %')}" for r in rows)
            + "".join(f"; real {r.get('dance', '')} {_f(r['repeat_auc'])} / "
                      f"{_f(r['strongest_repeat_percentile'], '{:.0f} %')}" for r in real)}]
    twins = _off_diagonal(structure["across"].get("model", {}).get("twins", []))
    if twins.size:
        out.append({"target": f"different songs, different dances: at most {MAX_TWINS:.0%} of a dance's bars with "
                              f"a twin in another song's", "holds": bool(np.all(twins <= MAX_TWINS)),
                    "model": float(np.median(twins)), "other": None, "folds": songs,
                    "detail": f"twins {_spread(twins)} over {twins.size} ordered pairs"})
    constant = [v["constant"] for v in structure.get("replaced", {}).get("model", {}).values() if "constant" in v]
    if constant:
        changed = [c["bars_changed"] for c in constant]
        out.append({"target": f"constant music changes at least {MIN_CONSTANT_CHANGE:.0%} of the bars' vocabularies",
                    "holds": all(np.isfinite(c) and c >= MIN_CONSTANT_CHANGE for c in changed), "model": None,
                    "other": None, "folds": songs,
                    "detail": f"bars changed {_spread(changed)}, pairs kept "
                              f"{_spread([c['pairs_kept'] for c in constant])}"})
    adv = [r for r in rows if "emission_advantage" in r]
    if adv:
        out.append({"target": "the music counts: the emission's per-bar advantage along the path at least the "
                              "transitions'", "holds": all(r["emission_advantage"] >= r["transition_advantage"]
                                                           for r in adv),
                    "model": None, "other": None, "folds": songs,
                    "detail": ", ".join(f"{r['song']} {_f(r['emission_advantage'])} vs "
                                        f"{_f(r['transition_advantage'])} nats" for r in adv)})
    return out
