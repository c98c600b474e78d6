# SPDX-License-Identifier: GPL-3.0-or-later
"""Generated dances on whole songs: do they move like the training dances, on the beat?

For each song (audio + its beats file), the dance a model generates on the song's
beats is measured as a viewer would judge it:

- **speed**: its upper-body speed relative to センター (``energy.upper_body_speed`` of
  the FK joints at 30 fps) against the mean of the training dances' own speeds;
- **on the beat**: its beat alignment (``metrics.beat_alignment``, FACT and Bailando)
  at the song's beats and at the same beats moved by half a beat, and their ratio
  (a dance on the beat scores well above the shifted beats);
- **variety and copies**: how many vocabularies it uses, and the share of its windows
  whose solo part (beats 1–2, ``blend.SOLO_SPAN``) lies within
  ``metrics.COPY_DISTANCE`` of a training window's;
- **feet** (:mod:`.foot_measures`, the dance planted as ``generate`` writes it): the report's
  skating, the planted share, the lower toe's 5th-percentile height and EDGE's PFC.

:func:`song_cases` finds songs with ``NAME.beats.txt`` beside them; :func:`synthesised_cases`
writes synthesised songs with their true beats.  Shapes: T frames, J joints, N bars.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model import blend
from . import foot_measures, metrics
from ..model.energy import upper_body_speed
from ..motion.skeleton import STANDARD

__all__ = ["SongCase", "AUDIO_SUFFIXES", "song_cases", "synthesised_cases", "dance_speed",
           "training_dance_speeds", "half_beat_shifted", "check_song", "whole_song_checks", "markdown_section"]

AUDIO_SUFFIXES = (".ogg", ".wav", ".flac", ".mp3")
FPS = 30.0


@dataclass(frozen=True)
class SongCase:
    """A song to check: ``name``, ``audio`` file, ``beats`` file (the reference beats)."""

    name: str
    audio: Path
    beats: Path


def song_cases(directory) -> list[SongCase]:
    """Every audio file in ``directory`` with a ``NAME.beats.txt`` beside it, by name."""
    directory = Path(directory)
    out = []
    for audio in sorted(directory.iterdir()):
        beats = audio.with_name(audio.stem + ".beats.txt")
        if audio.suffix.lower() in AUDIO_SUFFIXES and beats.is_file():
            out.append(SongCase(audio.stem, audio, beats))
    return out


def synthesised_cases(directory, tempos=(100.0, 150.0), *, bars: int = 48) -> list[SongCase]:
    """Synthesised songs (``synth.synthesize_song``, sections of 8 bars in three timbres)
    at ``tempos`` BPM, written as WAV + true beats into ``directory``."""
    import soundfile

    from ..music import beats as beats_mod, synth

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for bpm in tempos:
        y, sr, grid = synth.synthesize_song(bpm=float(bpm), bars=bars,
                                            sections=[(i % 3, 8) for i in range(bars // 8)], seed=int(bpm))
        name = f"synthesised_{bpm:g}bpm"
        soundfile.write(str(directory / f"{name}.wav"), y, sr)
        beats_mod.write_beats_file(directory / f"{name}.beats.txt", grid, header=f"{name}: true beats")
        out.append(SongCase(name, directory / f"{name}.wav", directory / f"{name}.beats.txt"))
    return out


def dance_speed(pose, fps: float = FPS) -> float:
    """Upper-body speed (units / s) of poses ``(T, 79)`` at ``fps``."""
    return upper_body_speed(STANDARD.joints_from_pose(np.asarray(pose, dtype=float)), fps)


def training_dance_speeds(dances, fps: float = FPS) -> dict:
    """{name: upper-body speed} of evaluation dances (``folds.EvalDance``) over their windows' span."""
    from .protocol import frame_times_of

    return {d.name: dance_speed(d.pose_at(frame_times_of(d, fps)), fps) for d in dances}


def half_beat_shifted(beat_times) -> np.ndarray:
    """``beat_times (B,)`` each moved half of its own beat later (the last by the previous beat's)."""
    b = np.asarray(beat_times, dtype=float)
    if b.size < 2:
        return b.copy()
    period = np.diff(b)
    return b + 0.5 * np.r_[period, period[-1]]


def _copies(model, vocab, training_solo_joints) -> float:
    """Share of the dance's windows whose solo part is a copy of a training window's."""
    t = model.grid_t[blend.solo_mask(model.grid_t)]
    gen = np.stack([metrics.pose_body_joints(model.window_poses(int(v), t)) for v in vocab])
    return float(np.mean(metrics.novelty(gen, training_solo_joints) < metrics.COPY_DISTANCE))


def training_solo_joints(model, pose_windows) -> np.ndarray:
    """Joints ``(N, S_solo, J_body, 3)`` of training windows ``(N, S, 79)`` on the solo part."""
    return metrics.pose_body_joints(np.asarray(pose_windows, dtype=float)[:, blend.solo_mask(model.grid_t)])


def check_song(model, case: SongCase, reference_speed: float, training_joints: np.ndarray, dance=None) -> dict:
    """The measures of the module docstring for one song (the dance generated at variation 0 and the
    model's beat accent, ``model.beat_accent``; or ``dance``, that dance already generated)."""
    from ..pipeline import generate_dance

    if dance is None:
        dance = generate_dance(case.audio, beats=case.beats, model=model)
    pose = np.asarray(dance.pose, dtype=float)
    speed = dance_speed(pose, dance.fps)
    body = metrics.pose_body_joints(pose)
    beat_times = dance.grid.times
    at = metrics.beat_alignment(body, dance.fps, beat_times)
    off = metrics.beat_alignment(body, dance.fps, half_beat_shifted(beat_times))
    feet = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(pose), dance.fps)
    return {"song": case.name, "tempo_bpm": float(dance.grid.tempo_bpm()), "bars": int(dance.bars.size),
            "skating": feet.report_skating, "planted_share": feet.planted_share, "lower_toe_p5": feet.lower_toe_p5,
            "pfc": feet.pfc,
            "beat_accent": float(model.beat_accent),
            "speed": speed, "speed_ratio": speed / reference_speed,
            "fact": at.fact, "bailando": at.bailando, "fact_shifted": off.fact, "bailando_shifted": off.bailando,
            "beat_ratio": (at.fact + at.bailando) / max(off.fact + off.bailando, 1e-9),
            "distinct_vocabularies": int(len(set(dance.vocab.tolist()))),
            "copies": _copies(model, dance.vocab, training_joints)}


def markdown_section(rows: list[dict], speeds: dict, *, credit: str = "") -> list[str]:
    """The report's section on whole songs: a table of :func:`check_song` rows and the reference."""
    from ..model.beat_accent import DEFAULT_BEAT_ACCENT

    model_beat_accent = rows[0].get("beat_accent", DEFAULT_BEAT_ACCENT) if rows else DEFAULT_BEAT_ACCENT
    reference = float(np.mean(list(speeds.values())))
    lines = ["## Whole songs: speed, beat and copies", "",
             "The dance the model trained on every dance of the manifest generates for each song on the "
             "song's own beats (its beats file), at variation 0 and the model's beat accent "
             f"(α = {model_beat_accent:g}). Speed: upper-body joints relative to "
             f"センター, units / s; the training dances' mean is {reference:.2f} u/s "
             f"({', '.join(f'{k} {v:.2f}' for k, v in speeds.items())}). Beat: FACT and Bailando alignment at "
             "the song's beats and at the beats moved half a beat (ratio: (FACT + Bailando) at the beats over "
             "the shifted). Copies: windows whose beats 1–2 lie within "
             f"{metrics.COPY_DISTANCE} u of a training window's. Feet (the dance planted, as `generate` writes "
             "it): the report's skating (u/s), the planted share, the lower toe's 5th-percentile height (u) and "
             "EDGE's PFC (see the protocol)." + (f" {credit}" if credit else ""), "",
             "| song | BPM | bars | speed (u/s) | × training mean | FACT | Bailando | FACT, ½ beat off | "
             "Bailando, ½ beat off | beat ratio | vocabularies used | copies | skating | planted | lower toe p5 | PFC |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['song']} | {r['tempo_bpm']:.1f} | {r['bars']} | {r['speed']:.2f} | "
                     f"{r['speed_ratio']:.2f} | {r['fact']:.3f} | {r['bailando']:.3f} | {r['fact_shifted']:.3f} | "
                     f"{r['bailando_shifted']:.3f} | {r['beat_ratio']:.2f} | {r['distinct_vocabularies']} | "
                     f"{r['copies']:.0%} | {r.get('skating', float('nan')):.2f} | {r.get('planted_share', float('nan')):.2f} | "
                     f"{r.get('lower_toe_p5', float('nan')):.2f} | {r.get('pfc', float('nan')):.2f} |")
    return lines + [""]


def whole_song_checks(dances, source, song_dirs, output, model, progress, *, structure: bool = True) -> dict:
    """:func:`check_song` rows of ``model`` (a Model, a model file, or None for the bundled one)
    for the songs of ``song_dirs``, the songs of the manifest ``source`` with beats files, and two
    synthesised songs written into ``output/songs``; the training dances' speeds from ``dances``
    (``folds.EvalDance``); and on the real songs (not the synthesised), the structure section
    (``structure_checks.structure_checks`` of the model, the baselines on ``dances`` and the real dances
    on their songs): ``{"rows": [...], "speeds": {dance: u/s}, "model": path, "structure": {...}}``."""
    from .. import manifest as manifest_mod, pipeline
    from ..errors import UserInputError
    from .structure_checks import structure_checks

    cases = []
    for d in song_dirs:
        if not Path(d).is_dir():
            raise UserInputError(f"--songs {d}: no such folder; give folders of songs with NAME.beats.txt beside them")
        cases += song_cases(d)
    if Path(source).is_file():
        for spec in manifest_mod.read_manifest(source).dances:
            if spec.audio is not None and spec.beats_file is not None:
                cases.append(SongCase(spec.audio.stem, spec.audio, spec.beats_file))
    cases += synthesised_cases(Path(output) / "songs")
    model = pipeline.resolve_model(model)
    speeds = training_dance_speeds(dances)
    reference = sum(speeds.values()) / len(speeds)
    joints = training_solo_joints(model, np.concatenate([d.pose_windows for d in dances]))
    rows, generated = [], {}
    share = 0.5 if structure else 1.0
    for i, case in enumerate(cases):
        progress(share * i / len(cases), case.name)
        generated[case.name] = pipeline.generate_dance(case.audio, beats=case.beats, model=model)
        rows.append(check_song(model, case, reference, joints, dance=generated[case.name]))
    out = {"rows": rows, "speeds": speeds, "model": str(model.path or "the given model")}
    real = [c for c in cases if not c.name.startswith("synthesised")]
    if structure and real:
        out["structure"] = structure_checks(real, model, dances=dances, generated=generated,
                                            progress=lambda f, m="": progress(share + (1 - share) * f, m))
    progress(1.0, "done")
    return out
