# SPDX-License-Identifier: GPL-3.0-or-later
"""Issue 23's kill probe: `generate -o A --npz B`, `bake` and `train`, killed at random moments.

Each run starts from old outputs, is sent SIGKILL or SIGINT after a random delay (0 .. the
command's usual time), and then the outputs are checked: the old ones, or all new ones, never a
mix; after the next (completed) run no temporary is left beside them.  On SIGINT stderr must be
the one line "machinedancing: interrupted" (exit 130), with no traceback.

    python training/kill_probe.py --runs 30 --work /tmp/kill_probe

Prints the counts per command and signal.  Needs nothing but the checkout (a synthetic song,
dance and model are made in --work).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "addon"), str(ROOT / "tests" / "core")]

OLD = b"old output\n"


def _env() -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "addon"))
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    return env


def _prepare(work: Path) -> dict:
    """A song, its beats, a model, a VMD dance and a manifest (synthetic, from the tests' builders)."""
    import choreography
    from machinedancing.core.motion.vmd_file import write_vmd

    work.mkdir(parents=True, exist_ok=True)
    choreography.trained()[0].save(work / "model.npz")
    arr = choreography.arrangement(10, seed=5)
    y, sr, grid = choreography.song(arr, 126.0, seed=5)
    choreography.write_song_wav(work / "song.wav", y, sr)
    choreography.write_beats(work / "song.beats.txt", grid)
    return {"work": work}


def _complete(path: Path) -> bool:
    """Whether ``path`` is a whole output its reader takes (a model's metadata differs run to run)."""
    from machinedancing.core.motion.vmd_file import read_vmd

    try:
        if path.suffix == ".vmd":
            read_vmd(path)
        else:
            with np.load(path, allow_pickle=False) as npz:
                for k in npz.files:
                    npz[k]
    except Exception:
        return False
    return True


def _one(cmd: list[str], outputs: list[Path], sig: int, delay: float) -> str:
    for p in outputs:
        p.write_bytes(OLD)
    proc = subprocess.Popen([sys.executable, "-m", "machinedancing", *cmd], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=_env())
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=900)
    err = err.decode(errors="replace")
    state = ["old" if p.read_bytes() == OLD else ("new" if _complete(p) else "broken") for p in outputs]
    if len(set(state)) > 1 or "broken" in state:
        return f"MIX {state}"
    if (sig == signal.SIGINT and proc.returncode in (1, -signal.SIGINT) and "Traceback" in err
            and str(ROOT / "addon") not in err):
        return "python start-up traceback"       # Python's own start-up (site, runpy), before our first line
    if sig == signal.SIGINT and proc.returncode not in (0, 130, -signal.SIGINT):
        return f"EXIT {proc.returncode}: {err[-300:]!r}"
    if sig == signal.SIGINT and proc.returncode == 130 and err != "machinedancing: interrupted\n":
        return f"STDERR {err[-300:]!r}"
    if sig == signal.SIGINT and proc.returncode == -signal.SIGINT and err:
        return f"STDERR(startup) {err[-300:]!r}"
    return state[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=30, help="runs per command and signal (default 30)")
    parser.add_argument("--work", type=Path, default=Path("/tmp/kill_probe"))
    parser.add_argument("--seed", type=int, default=23)
    parser.add_argument("--commands", default="generate,bake,train")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    w = args.work
    _prepare(w)
    out = w / "out"
    out.mkdir(exist_ok=True)
    commands = {
        "generate": (["generate", str(w / "song.wav"), "-m", str(w / "model.npz"), "--beats",
                      str(w / "song.beats.txt"), "-q", "-o", str(out / "a.vmd"), "--npz", str(out / "b.npz")],
                     [out / "a.vmd", out / "b.npz"]),
        "bake": (["bake", str(out / "dance.vmd"), "-o", str(out / "baked.npz")], [out / "baked.npz"]),
        "train": (["train", str(w / "train_set"), "--vocab", "4", "--music", "2", "-o", str(out / "model.npz"), "-q"],
                  [out / "model.npz"]),
    }
    # the reference outputs of a completed run, and the run's usual time
    subprocess.run([sys.executable, "-m", "machinedancing", *commands["generate"][0]], check=True, env=_env(),
                   stdout=subprocess.DEVNULL)
    (out / "a.vmd").rename(out / "dance.vmd")
    (w / "train_set").mkdir(exist_ok=True)              # a folder of one dance and its song
    (w / "train_set" / "song.vmd").write_bytes((out / "dance.vmd").read_bytes())
    (w / "train_set" / "song.wav").write_bytes((w / "song.wav").read_bytes())
    report = {}
    for name in args.commands.split(","):
        cmd, outputs = commands[name]
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "machinedancing", *cmd], check=True, env=_env(),
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        usual = time.perf_counter() - t0
        for sig in (signal.SIGKILL, signal.SIGINT):
            counts = Counter()
            for _ in range(args.runs):
                delay = float(rng.uniform(0.0, usual * 1.1)) if rng.random() < 0.8 else float(rng.uniform(0, 0.06))
                counts[_one(cmd, outputs, sig, delay)] += 1
            # the next completed run leaves no temporary beside the outputs
            done = subprocess.run([sys.executable, "-m", "machinedancing", *cmd], env=_env(),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if done.returncode != 0:
                counts[f"NEXT RUN FAILED {done.stderr[-400:]!r}"] += 1
            stray = sorted(p.name for p in out.iterdir() if "~md" in p.name)
            counts["stray after the next run"] = len(stray)
            report[(name, signal.Signals(sig).name)] = dict(counts)
            print(f"{name:9s} {signal.Signals(sig).name:8s} usual {usual:5.1f} s: {dict(counts)}", flush=True)
    bad = sum(v for counts in report.values() for k, v in counts.items()
              if k.startswith(("MIX", "EXIT", "STDERR", "NEXT")) or (k == "stray after the next run" and v))
    print(f"bad outcomes: {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
