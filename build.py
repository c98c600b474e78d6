#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""MachineDancing's one entry point for developers and CI.

    python build.py setup     make .venv (bpy 5.0.1) and .venv-bpy42 (bpy 4.2 LTS) with pinned packages
    python build.py test      run the tests (core + Blender 5.0, then the Blender tests on 4.2)
    python build.py demo [AUDIO]  the main job: a song (synthesised, or AUDIO) -> out/demo/
    python build.py train     train the bundled model from ../shared/data/mmd (+ its MODEL_CARD.md)
    python build.py bench     run the benchmarks, print the figures, write out/bench.json
    python build.py report    the evaluation report -> out/report/report.md
    python build.py dist      the extension zips (scipy, soundfile, soxr as wheels) -> dist/

Only Python 3.11 is needed to start: every command first makes sure the
virtual environments exist, installing what is pinned in requirements/.
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
ADDON_DIR = ROOT / "addon"
REQUIREMENTS = ROOT / "requirements"

#: (directory, bpy requirements file) per environment; the first is the main one.
ENVIRONMENTS = {
    "5.0": (ROOT / ".venv", REQUIREMENTS / "bpy-5.0.txt"),
    "4.2": (ROOT / ".venv-bpy42", REQUIREMENTS / "bpy-4.2.txt"),
}
MAIN_ENV = "5.0"


def log(msg: str) -> None:
    print(f"[build] {msg}", flush=True)


def env_python(name: str = MAIN_ENV) -> Path:
    return ENVIRONMENTS[name][0] / "bin" / "python"


def _requirements_digest(bpy_req: Path) -> str:
    h = hashlib.sha256()
    for f in (REQUIREMENTS / "dev.txt", bpy_req):
        h.update(f.read_bytes())
    return h.hexdigest()


def ensure_env(name: str = MAIN_ENV) -> Path:
    """Create (or bring up to date) one virtual environment; return its python."""
    directory, bpy_req = ENVIRONMENTS[name]
    python = directory / "bin" / "python"
    stamp = directory / ".machinedancing-requirements"
    digest = _requirements_digest(bpy_req)
    if python.exists() and stamp.exists() and stamp.read_text() == digest:
        return python
    if sys.version_info[:2] != (3, 11):
        sys.exit(f"[build] Python 3.11 is needed (bpy wheels exist for 3.11 only); "
                 f"this is {sys.version.split()[0]}. Run: python3.11 build.py …")
    log(f"setting up {directory.name} (Blender {name}); this downloads about 1.4 GB once")
    if not python.exists():
        venv.EnvBuilder(with_pip=True, clear=True).create(directory)
    subprocess.run([str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q",
                    "-r", str(REQUIREMENTS / "dev.txt"), "-r", str(bpy_req)], check=True)
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # Make `import machinedancing` and `python -m machinedancing` work from anywhere.
    Path(site, "machinedancing-dev.pth").write_text(str(ADDON_DIR) + "\n")
    stamp.write_text(digest)
    return python


def run_env(args: list[str], name: str = MAIN_ENV, check: bool = True, **kwargs) -> int:
    python = ensure_env(name)
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    env["PYTHONPATH"] = os.pathsep.join([str(ADDON_DIR), str(ROOT)] + (
        [env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    proc = subprocess.run([str(python)] + args, cwd=ROOT, env=env, **kwargs)
    if check and proc.returncode != 0:
        sys.exit(proc.returncode)
    return proc.returncode


def cmd_setup(argv: list[str]) -> None:
    for name in ENVIRONMENTS:
        ensure_env(name)
    log("environments ready: " + ", ".join(str(d.relative_to(ROOT)) for d, _ in ENVIRONMENTS.values()))


def cmd_test(argv: list[str]) -> None:
    """All tests on Blender 5.0's bpy, then the Blender tests again on 4.2 LTS."""
    for name in ENVIRONMENTS:
        ensure_env(name)
    codes = []
    log("tests on bpy 5.0 (core + Blender)")
    codes.append(run_env(["-m", "pytest", "tests", *argv], MAIN_ENV, check=False))
    log("Blender tests on bpy 4.2 LTS")
    codes.append(run_env(["-m", "pytest", "tests/blender", *argv], "4.2", check=False))
    failed = [c for c in codes if c not in (0,)]
    if failed:
        sys.exit(failed[0])
    log("all tests passed")


def cmd_bench(argv: list[str]) -> None:
    run_env(["benchmarks/run.py", *argv])


def cmd_train(argv: list[str]) -> None:
    """Train the bundled model, then write its MODEL_CARD.md (skip the card with --no-card)."""
    card = "--no-card" not in argv
    argv = [a for a in argv if a != "--no-card"]
    run_env(["-m", "machinedancing", "train", "training/manifest.toml",
             "-o", "addon/machinedancing/models/default.npz", *argv])
    if card:
        run_env(["training/model_card.py"])


def cmd_demo(argv: list[str]) -> None:
    run_env(["blender_scripts/demo.py", *argv])


def cmd_report(argv: list[str]) -> None:
    """The evaluation report; with ../shared/data/music beside the project, also the whole-song
    checks and their contact sheets (rendered first, so the report links them)."""
    music = ROOT.parent / "shared" / "data" / "music"
    if os.environ.get("MACHINEDANCING_SHARED_DATA"):
        music = Path(os.environ["MACHINEDANCING_SHARED_DATA"]) / "music"
    songs = []
    if music.is_dir():
        run_env(["blender_scripts/report_sheets.py", str(music), "-o", "out/report/sheets"])
        songs = ["--songs", str(music)]
    else:
        log(f"{music} is absent: the report has no whole-song checks")
    run_env(["-m", "machinedancing", "evaluate", "training/manifest.toml", "-o", "out/report", *songs, *argv])


def cmd_dist(argv: list[str]) -> None:
    run_env(["tools/dist.py", *argv])


COMMANDS = {
    "setup": cmd_setup, "test": cmd_test, "demo": cmd_demo, "train": cmd_train,
    "bench": cmd_bench, "report": cmd_report, "dist": cmd_dist,
}


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in COMMANDS:
        print(__doc__)
        sys.exit(0 if len(sys.argv) >= 2 and sys.argv[1] in ("-h", "--help") else 2)
    COMMANDS[sys.argv[1]](sys.argv[2:])


if __name__ == "__main__":
    main()
