#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""``python build.py dist``: the Blender extension zip(s), scipy, soundfile and soxr bundled as wheels.

    python tools/dist.py [--platforms linux-x64,windows-x64,macos-arm64] [--this-platform-only]
                         [--output-dir dist] [--smoke-test]

1. Copies ``addon/machinedancing`` into ``build/dist/stage/machinedancing``
   (no caches), the bundled model included.
2. Downloads, per Blender platform, the wheels of what the add-on runs on
   (:data:`TOP_LEVEL_REQUIREMENTS`: scipy for the GP and the FFTs, soundfile to
   read songs, soxr to resample them, threadpoolctl to keep BLAS on one thread
   for the small GP matrices, and what they need: cffi, pycparser) for
   CPython 3.11 with ``pip download --only-binary=:all: --platform ...``, at
   the versions pinned in ``requirements/dev.txt`` (the ones the tests run on),
   resolved against ``numpy==1.24.3`` -- the oldest numpy a supported Blender
   ships (4.2 LTS; 5.0 ships 1.26.4) -- so every pin is checked to accept it.
   numpy itself is never bundled: Blender's own is used.  The wheels are
   cached in ``build/dist/wheels/<platform>/``.
3. Writes the wheel list and the platforms into the staged
   ``blender_manifest.toml`` (the source manifest is never changed).
4. Builds one zip per platform with Blender's own extension tool
   (``blender_ext.py build --split-platforms``; the bpy module ships it) into
   ``dist/``, then runs ``blender_ext.py validate`` on each zip with the tool
   of every installed Blender version (5.0 and 4.2) and fails loudly if any
   does not pass.
5. ``--smoke-test``: installs this machine's wheels (offline, from the cache)
   into a fresh virtual environment with numpy 1.24.3 and nothing else, and
   runs the staged add-on's core there on a synthesised song (load, MFCC
   features, beats and bars) -- proof that the bundle works with the oldest
   numpy and needs nothing more.

librosa is not bundled: the add-on's audio front end, features and beat
tracker are its own numpy/scipy code; librosa stays a development dependency
(``requirements/dev.txt``: the oracle the MFCC tests compare with, the peer of
``evaluate-beats``).  A platform whose wheels do not exist at the pinned
versions is reported and left out; this machine's platform failing is an error.
Exit codes: 0 success, 1 a step failed (the message says which).
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import platform as platform_module
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE_DIR = ROOT / "addon" / "machinedancing"
MANIFEST_NAME = "blender_manifest.toml"
PINS_FILE = ROOT / "requirements" / "dev.txt"
BUILD_DIR = ROOT / "build" / "dist"
DEFAULT_OUTPUT = ROOT / "dist"

#: What the extension needs at run time beyond Blender's own Python (numpy comes from Blender).
TOP_LEVEL_REQUIREMENTS = ("scipy", "soundfile", "soxr", "threadpoolctl")
#: Never bundled: Blender ships numpy (1.24.3 in 4.2 LTS, 1.26.4 in 5.0), and extensions share one site-packages.
NEVER_BUNDLED = ("numpy",)
#: The oldest numpy of a supported Blender; every bundled pin must accept it.
OLDEST_BLENDER_NUMPY = "1.24.3"
PYTHON_VERSION = "3.11"

#: Blender platform -> the wheel platform tags pip may take for it (Blender 4.2+ needs glibc 2.28, macOS 11.2).
PLATFORM_TAGS = {
    "linux-x64": [f"manylinux_2_{v}_x86_64" for v in range(17, 29)] + ["manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": [f"macosx_{v}_arm64" for v in ("11_0", "12_0", "13_0", "14_0")]
                   + [f"macosx_{v}_universal2" for v in ("10_9", "10_13", "11_0", "12_0")],
    "macos-x64": [f"macosx_{v}_x86_64" for v in ("10_9", "10_13", "10_14", "10_15", "11_0", "12_0", "13_0",
                                                  "14_0")]
                 + [f"macosx_{v}_universal2" for v in ("10_9", "10_13", "11_0", "12_0")],
}
DEFAULT_PLATFORMS = ("linux-x64", "windows-x64", "macos-arm64", "macos-x64")


class DistError(Exception):
    """A step of the distribution build failed; the text says which and why."""


def log(msg: str) -> None:
    print(f"[dist] {msg}", flush=True)


# --------------------------------------------------------------------------- Blender's extension tool

def blender_ext_tools() -> dict[str, Path]:
    """``{blender version: blender_ext.py}`` for every bpy installed in the project's environments.

    The current interpreter's bpy comes first; the other environments
    (``.venv``, ``.venv-bpy42``) are found by path, so no second bpy is imported.
    """
    tools: dict[str, Path] = {}
    candidates = []
    try:
        import importlib.util
        spec = importlib.util.find_spec("bpy")
        if spec is not None and spec.submodule_search_locations:
            candidates += list(spec.submodule_search_locations)
    except (ImportError, ValueError):
        pass
    for env in (".venv", ".venv-bpy42"):
        candidates += glob.glob(str(ROOT / env / "lib" / "python3.*" / "site-packages" / "bpy"))
    for bpy_dir in candidates:
        for tool in sorted(glob.glob(os.path.join(bpy_dir, "*", "scripts", "addons_core", "bl_pkg", "cli",
                                                  "blender_ext.py"))):
            version = Path(tool).parts[-6]
            tools.setdefault(version, Path(tool))
    if not tools:
        raise DistError("Blender's extension tool (bpy/<version>/scripts/addons_core/bl_pkg/cli/blender_ext.py) "
                        "was not found: run `python build.py setup` first")
    return dict(sorted(tools.items(), key=lambda kv: [int(x) for x in kv[0].split(".")], reverse=True))


def run_blender_ext(tool: Path, args: list[str]) -> tuple[int, str]:
    proc = subprocess.run([sys.executable, str(tool), *args], capture_output=True, text=True)
    return proc.returncode, (proc.stdout + proc.stderr).strip()


# --------------------------------------------------------------------------- wheels

def read_pins(path: Path = PINS_FILE) -> dict[str, str]:
    """``{normalised name: version}`` from a ``name==version`` requirements file."""
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)\s*==\s*([^\s;]+)", line)
        if m is None:
            raise DistError(f"{path}: cannot read the pin {line!r} (expected name==version)")
        pins[normalise(m.group(1))] = m.group(2)
    return pins


def normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def wheel_project(filename: str) -> str:
    return normalise(filename.split("-", 1)[0])


def download_wheels(blender_platform: str, pins: dict[str, str], cache: Path) -> list[Path]:
    """The wheels (numpy excluded) for one Blender platform, downloaded into ``cache/<platform>``.

    Raises :class:`DistError` when pip cannot find wheels for every package.
    """
    dest = cache / blender_platform
    dest.mkdir(parents=True, exist_ok=True)
    constraints = dest / "constraints.txt"
    lines = [f"{name}=={version}" for name, version in pins.items() if name not in NEVER_BUNDLED]
    lines.append(f"numpy=={OLDEST_BLENDER_NUMPY}")
    constraints.write_text("\n".join(lines) + "\n")
    requirements = []
    for name in TOP_LEVEL_REQUIREMENTS:
        if normalise(name) not in pins:
            raise DistError(f"{PINS_FILE}: {name} is not pinned; pin it so the bundle matches the tested versions")
        requirements.append(f"{name}=={pins[normalise(name)]}")
    cmd = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "--quiet",
           "--only-binary=:all:", "--python-version", PYTHON_VERSION, "--implementation", "cp",
           "--abi", "cp311", "--abi", "abi3", "--abi", "none", "--dest", str(dest), "-c", str(constraints)]
    for tag in PLATFORM_TAGS[blender_platform]:
        cmd += ["--platform", tag]
    proc = subprocess.run(cmd + requirements, capture_output=True, text=True)
    if proc.returncode != 0:
        errors = [ln for ln in (proc.stdout + proc.stderr).splitlines() if "ERROR" in ln]
        raise DistError(f"{blender_platform}: pip found no complete set of wheels at the pinned versions: "
                        + " | ".join(errors[:3]))
    # The cache may hold wheels of earlier pins: keep those at the pinned versions (the closure is pruned later).
    wheels = sorted(p for p in dest.glob("*.whl")
                    if pins.get(wheel_project(p.name)) == p.name.split("-")[1] or wheel_project(p.name) in NEVER_BUNDLED)
    bad = [p.name for p in wheels if wheel_project(p.name) in NEVER_BUNDLED]
    wheels = [p for p in wheels if wheel_project(p.name) not in NEVER_BUNDLED]
    if bad:
        log(f"{blender_platform}: leaving out {', '.join(bad)} (Blender ships numpy)")
    for p in wheels:
        version = p.name.split("-")[1]
        pinned = pins.get(wheel_project(p.name))
        if pinned is not None and version != pinned:
            raise DistError(f"{p.name}: version {version} is not the pinned {pinned}")
    return wheels


def closure_from_metadata(wheels: list[Path]) -> set[str]:
    """Projects reachable from the top-level requirements through the wheels' ``Requires-Dist``.

    Used to drop cached wheels that are not (or no longer) in the dependency
    closure.  Extras and environment markers for other Pythons are skipped.
    """
    import zipfile
    requires: dict[str, list[str]] = {}
    for p in wheels:
        with zipfile.ZipFile(p) as z:
            meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
            text = z.read(meta).decode("utf-8", "replace")
        deps = []
        for line in text.splitlines():
            if not line.startswith("Requires-Dist:"):
                continue
            spec = line.split(":", 1)[1].strip()
            name, _, marker = spec.partition(";")
            if marker and ("extra" in marker or "python_version >= \"3.13\"" in marker
                           or "python_version>=\"3.13\"" in marker.replace(" ", "")):
                continue
            if marker and not _marker_holds(marker):
                continue
            deps.append(normalise(re.split(r"[\s<>=!~\[(]", name.strip(), maxsplit=1)[0]))
        requires[wheel_project(p.name)] = deps
    seen: set[str] = set()
    todo = [normalise(n) for n in TOP_LEVEL_REQUIREMENTS]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        todo += requires.get(name, [])
    return seen


def _marker_holds(marker: str) -> bool:
    """Evaluate an environment marker for CPython 3.11 on any OS (unknown markers count as true)."""
    try:
        from packaging.markers import Marker
    except ImportError:
        return True
    try:
        return Marker(marker).evaluate({"python_version": PYTHON_VERSION, "python_full_version": "3.11.9",
                                        "implementation_name": "cpython", "platform_python_implementation":
                                        "CPython", "extra": ""})
    except Exception:
        return True


# --------------------------------------------------------------------------- manifest & staging

def stage_package(stage_root: Path, package_dir: Path = PACKAGE_DIR) -> Path:
    """Copy the extension's sources into ``stage_root/<package>`` (no caches, no built zips)."""
    if not (package_dir / MANIFEST_NAME).is_file():
        raise DistError(f"{package_dir / MANIFEST_NAME} is missing: the extension has no manifest yet")
    target = stage_root / package_dir.name
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(package_dir, target, ignore=shutil.ignore_patterns(
        "__pycache__", "*.pyc", "*.pyo", "*.zip", "wheels", ".*", "*.blend1"))
    return target


_ASSIGNMENT = re.compile(r"^(wheels|platforms)\s*=\s*\[[^\]]*\]\s*\n?", re.MULTILINE)


def write_built_manifest(manifest_path: Path, wheels: list[str], platforms: list[str]) -> dict:
    """Put ``wheels`` and ``platforms`` into a (staged) manifest, keeping everything else as written.

    Existing top-level ``wheels``/``platforms`` assignments are replaced; the
    new ones go before the first table.  Returns the parsed result.
    """
    text = manifest_path.read_text(encoding="utf-8")
    text = _ASSIGNMENT.sub("", text)
    block = ("# Written by tools/dist.py: the bundled wheels (numpy excluded: Blender ships it).\n"
             + "platforms = [" + ", ".join(json.dumps(p) for p in platforms) + "]\n"
             + "wheels = [\n" + "".join(f"  {json.dumps(w)},\n" for w in wheels) + "]\n\n")
    m = re.search(r"^\[", text, re.MULTILINE)
    text = text[:m.start()] + block + text[m.start():] if m else text.rstrip("\n") + "\n\n" + block
    manifest_path.write_text(text, encoding="utf-8")
    parsed = tomllib.loads(text)
    if parsed.get("wheels") != wheels or parsed.get("platforms") != platforms:
        raise DistError(f"{manifest_path}: the written wheel list did not read back the same")
    return parsed


def this_platform() -> str:
    system = {"darwin": "macos", "windows": "windows", "linux": "linux"}.get(platform_module.system().lower(),
                                                                            platform_module.system().lower())
    machine = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64", "arm64": "arm64"}.get(
        platform_module.machine().lower(), platform_module.machine().lower())
    return f"{system}-{machine}"


# --------------------------------------------------------------------------- smoke test

SMOKE_SCRIPT = r"""
import sys
import numpy, scipy, soundfile, soxr, threadpoolctl
assert numpy.__version__ == "{numpy}", numpy.__version__
for banned in ("librosa", "numba", "sklearn"):
    try:
        __import__(banned)
    except ImportError:
        continue
    raise SystemExit(f"{{banned}} is installed in the smoke environment: the bundle must not need it")
from machinedancing.core.music import audio, beats, synth
y, sr, truth = synth.synthesize_song(bpm=124.0, bars=12, sections=[0, 1, 2, 3], seed=3)
soundfile.write("song.flac", y, sr)
y44 = soxr.resample(y, sr, 44100)
soundfile.write("song44.wav", y44, 44100)
y, sr = audio.load_audio("song44.wav")                   # soundfile + soxr back to 22050 Hz
features = audio.compute_features(y, sr)
grid = beats.detect_beats(y, sr)
assert features.values.shape[1] == 32 and numpy.isfinite(features.values).all()
assert abs(grid.tempo_bpm() - 124.0) < 1.5 and grid.num_bars >= 10, grid
print("numpy", numpy.__version__, "scipy", scipy.__version__, "soundfile", soundfile.__version__,
      "soxr", soxr.__version__, "| 124 BPM song -> %.1f BPM, %d bars; MFCC %s" % (grid.tempo_bpm(), grid.num_bars,
                                                                              features.values.shape))
"""


def smoke_test(wheels: list[Path], cache: Path, stage_root: Path) -> str:
    """Install ``wheels`` + numpy 1.24.3 into a fresh venv (offline for the wheels) and run the staged
    add-on's core (``stage_root/machinedancing``) there."""
    numpy_dir = cache / "numpy-smoke"
    numpy_dir.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run([sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "--quiet",
                           "--only-binary=:all:", "--no-deps", "--dest", str(numpy_dir),
                           f"numpy=={OLDEST_BLENDER_NUMPY}"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise DistError(f"smoke test: could not fetch numpy {OLDEST_BLENDER_NUMPY}: {proc.stderr.strip()[-300:]}")
    with tempfile.TemporaryDirectory(prefix="md-dist-smoke-") as tmp:
        env_dir = Path(tmp) / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(env_dir)], check=True)
        py = env_dir / "bin" / "python"
        files = [str(p) for p in wheels] + [str(p) for p in numpy_dir.glob("numpy-*.whl")]
        proc = subprocess.run([str(py), "-m", "pip", "install", "--disable-pip-version-check", "--quiet",
                               "--no-index", *files], capture_output=True, text=True)
        if proc.returncode != 0:
            raise DistError("smoke test: the bundled wheels do not install together with numpy "
                            f"{OLDEST_BLENDER_NUMPY}: {(proc.stdout + proc.stderr).strip()[-500:]}")
        env = dict(os.environ, PYTHONPATH=str(stage_root))
        proc = subprocess.run([str(py), "-c", SMOKE_SCRIPT.format(numpy=OLDEST_BLENDER_NUMPY)],
                              capture_output=True, text=True, env=env, cwd=tmp)
        if proc.returncode != 0:
            raise DistError(f"smoke test: the add-on's core fails with the bundled wheels and numpy "
                            f"{OLDEST_BLENDER_NUMPY}: {(proc.stdout + proc.stderr).strip()[-800:]}")
        return proc.stdout.strip()


# --------------------------------------------------------------------------- main

def build(platforms: list[str], output_dir: Path, smoke: bool, package_dir: Path = PACKAGE_DIR) -> list[Path]:
    tools = blender_ext_tools()
    log("Blender extension tools: " + ", ".join(f"{v} ({t})" for v, t in tools.items()))
    pins = read_pins()
    cache = BUILD_DIR / "wheels"
    here = this_platform()

    per_platform: dict[str, list[Path]] = {}
    for plat in platforms:
        if plat not in PLATFORM_TAGS:
            raise DistError(f"unknown platform {plat!r}; known: {', '.join(PLATFORM_TAGS)}")
        try:
            wheels = download_wheels(plat, pins, cache)
        except DistError as exc:
            if plat == here:
                raise
            log(f"SKIPPING {plat}: {exc}")
            continue
        closure = closure_from_metadata(wheels)
        dropped = [p.name for p in wheels if wheel_project(p.name) not in closure]
        wheels = [p for p in wheels if wheel_project(p.name) in closure]
        if dropped:
            log(f"{plat}: not in the dependency closure, left out: {', '.join(dropped)}")
        size = sum(p.stat().st_size for p in wheels) / 1e6
        log(f"{plat}: {len(wheels)} wheels, {size:.0f} MB")
        per_platform[plat] = wheels
    if not per_platform:
        raise DistError("no platform has a complete set of wheels")

    stage = stage_package(BUILD_DIR / "stage", package_dir)
    wheel_dir = stage / "wheels"
    wheel_dir.mkdir()
    names: list[str] = []
    for wheels in per_platform.values():
        for p in wheels:
            if not (wheel_dir / p.name).exists():
                shutil.copy2(p, wheel_dir / p.name)
                names.append(f"./wheels/{p.name}")
    names.sort()
    manifest = write_built_manifest(stage / MANIFEST_NAME, names, list(per_platform))
    ext_id, version = manifest["id"], manifest["version"]

    output_dir.mkdir(parents=True, exist_ok=True)
    for old in output_dir.glob(f"{ext_id}-{version}-*.zip"):
        old.unlink()
    newest_version, newest_tool = next(iter(tools.items()))
    code, out = run_blender_ext(newest_tool, ["build", "--source-dir", str(stage), "--output-dir",
                                              str(output_dir), "--split-platforms"])
    print(out)
    zips = sorted(output_dir.glob(f"{ext_id}-{version}-*.zip"))
    if code != 0 or len(zips) != len(per_platform):
        raise DistError(f"Blender {newest_version}'s `extension build` failed (exit {code}); output above")

    failures = []
    for z in zips:
        for blender_version, tool in tools.items():
            code, out = run_blender_ext(tool, ["validate", str(z)])
            verdict = "passes" if code == 0 and "error" not in out.lower() else "FAILS"
            log(f"validate ({blender_version}) {z.name}: {verdict}: {out.splitlines()[-1] if out else ''}")
            if verdict != "passes":
                failures.append(f"{z.name} with Blender {blender_version}: {out}")
    if failures:
        raise DistError("Blender's `extension validate` rejects the package:\n" + "\n".join(failures))

    if smoke:
        if here not in per_platform:
            raise DistError(f"--smoke-test: this machine's platform {here} was not built")
        log(f"smoke test on {here} with numpy {OLDEST_BLENDER_NUMPY}: "
            + smoke_test(per_platform[here], cache, stage.parent))

    for z in zips:
        log(f"wrote {z.relative_to(ROOT) if z.is_relative_to(ROOT) else z} ({z.stat().st_size / 1e6:.0f} MB)")
    return zips


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python build.py dist", description=__doc__.split("\n\n")[0])
    parser.add_argument("--platforms", default=",".join(DEFAULT_PLATFORMS),
                        help=f"comma-separated Blender platforms (default: {','.join(DEFAULT_PLATFORMS)})")
    parser.add_argument("--this-platform-only", action="store_true",
                        help=f"only this machine's platform ({this_platform()})")
    parser.add_argument("--output-dir", type=Path, default=DEFAULT_OUTPUT, help="where the zips go (default: dist/)")
    parser.add_argument("--smoke-test", action="store_true",
                        help=f"also install this platform's wheels with numpy {OLDEST_BLENDER_NUMPY} in a fresh "
                             "venv and run the add-on's audio analysis there")
    parser.add_argument("--package-dir", type=Path, default=PACKAGE_DIR,
                        help="the extension's source folder (default: addon/machinedancing)")
    args = parser.parse_args(argv)
    platforms = [this_platform()] if args.this_platform_only else [p.strip() for p in args.platforms.split(",")
                                                                    if p.strip()]
    import time
    started = time.perf_counter()
    try:
        build(platforms, args.output_dir.resolve(), args.smoke_test, args.package_dir.resolve())
        log(f"done in {time.perf_counter() - started:.0f} s")
    except DistError as exc:
        print(f"[dist] FAILED: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
