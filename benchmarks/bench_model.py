# SPDX-License-Identifier: GPL-3.0-or-later
"""Model benchmarks: training the bundled model; ``generate`` for a 3-minute song, warm and cold.

The 3-minute song is WAVEFILE (short) played twice and cut at 180 s when
``../shared/data`` is there, else a synthesised song.  The model is the
bundled one (``addon/machinedancing/models/default.npz``) if present, else a
small synthetic model trained here.  Warm: in this process, after one run
(best of 3, with the time of each stage).  Cold: a fresh
``python -m machinedancing generate`` subprocess with an empty
``NUMBA_CACHE_DIR`` (any first-call compile included), and again with the cache
it left.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import ROOT, best_of, shared_data_dir

_WORK = Path(tempfile.gettempdir()) / "machinedancing-bench-model"


def _song_3min() -> Path:
    import soundfile

    from machinedancing.core.music import audio, synth

    _WORK.mkdir(parents=True, exist_ok=True)
    path = _WORK / "song_3min.wav"
    if path.exists():
        return path
    shared = shared_data_dir()
    if shared is not None and (shared / "mmd" / "wavefile_short.mp3").is_file():
        y, sr = audio.load_audio(shared / "mmd" / "wavefile_short.mp3")
        y = np.concatenate([y, y])[: 180 * sr]
    else:
        rng = np.random.default_rng(0)
        bars = int(180 / (4 * 60 / 136.0))
        y, sr, _ = synth.synthesize_song(bpm=136.0, bars=bars, sections=rng.integers(0, 5, bars).tolist(), seed=0)
    soundfile.write(str(path), y, sr, subtype="PCM_16")
    return path


def _model_path() -> Path:
    from machinedancing.core.pipeline import BUNDLED_MODEL

    if BUNDLED_MODEL.is_file():
        return BUNDLED_MODEL
    path = _WORK / "synthetic_model.npz"
    if not path.exists():
        sys.path.insert(0, str(ROOT / "tests" / "core"))
        import choreography

        choreography.trained()[0].save(path)
    return path


def bench_train_bundled() -> dict:
    """Training the bundled model from training/manifest.toml (needs ../shared/data)."""
    if shared_data_dir() is None:
        print("    ../shared/data is absent: skipped")
        return {}
    from machinedancing.core import pipeline

    t0 = time.perf_counter()
    model, summary = pipeline.train(ROOT / "training" / "manifest.toml", seed=0)
    total = time.perf_counter() - t0
    return {"train bundled model (s)": total,
            "  of which preparing dances: bake, audio, beats (s)": summary["preparation_seconds"],
            "  of which clustering + HMM (s)": summary["training_seconds"],
            "training windows": summary["windows"], "K (dance vocabularies)": model.n_vocab,
            "Kz (music clusters)": model.n_music}


def bench_generate_warm() -> dict:
    """generate_dance for a 3-minute song in a warm process, with per-stage seconds."""
    from machinedancing.core import pipeline

    song, model_path = _song_3min(), _model_path()
    model = pipeline.resolve_model(model_path)
    pipeline.generate_dance(song, model=model)                      # warm up
    stages: dict = {}
    best = float("inf")
    for _ in range(3):
        timings: dict = {}
        t0 = time.perf_counter()
        dance = pipeline.generate_dance(song, model=model, timings=timings)
        elapsed = time.perf_counter() - t0
        if elapsed < best:
            best, stages = elapsed, timings
    vmd_s = best_of(lambda: pipeline.dance_to_vmd(dance), repeat=2)
    out = {"generate 3-min song, warm (s)": best}
    out.update({f"  stage: {k} (s)": v for k, v in stages.items()})
    out["  VMD building (s)"] = vmd_s
    out["  with variation 1.0 (s)"] = best_of(lambda: pipeline.generate_dance(song, model=model, variation=1.0,
                                                                            seed=1), repeat=2)
    out["bars"] = int(dance.bars.size)
    return out


def _cli_generate(env: dict, out: Path, song: Path, model: Path) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "machinedancing", "generate", str(song), "-m", str(model),
                           "-o", str(out), "-q"], env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr)
    return elapsed


def bench_generate_cold() -> dict:
    """`python -m machinedancing generate` for a 3-minute song in a new process (import + first calls)."""
    song, model = _song_3min(), _model_path()
    env = dict(os.environ, PYTHONPATH=str(ROOT / "addon"))
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        cold = _cli_generate(env, _WORK / "cold.vmd", song, model)
        cached = _cli_generate(env, _WORK / "cached.vmd", song, model)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import machinedancing.core.pipeline, machinedancing.core.music.audio, "
                    "machinedancing.core.music.beats, machinedancing.core.model.gp, scipy.fft"], env=env, check=True)
    imports = time.perf_counter() - t0
    return {"generate 3-min song, cold subprocess, empty NUMBA_CACHE_DIR (s)": cold,
            "generate 3-min song, new subprocess, cache filled (s)": cached,
            "  of which interpreter + imports (s)": imports,
            "VMD size (MB)": (_WORK / "cold.vmd").stat().st_size / 1e6}
