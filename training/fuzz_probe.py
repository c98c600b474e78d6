# SPDX-License-Identifier: GPL-3.0-or-later
"""Issue 23's big fuzz: many mutated BVHs, damaged models and bad beats files, beyond what CI runs.

    python training/fuzz_probe.py --bvh 2400 --cli 60

Every BVH goes through the reader and the converter in-process (the CI fuzz's check:
one-line BvhFormatError, a refusal of its joints, or finite poses, each within 2 s); ``--cli``
of them also through ``python -m machinedancing convert`` (exit 0 or 2, one line, no traceback).
The model and beats cases are the tests' own (tests/core/model, tests/core/music), run here too.
Prints the counts, the slowest case, and exits 1 on any traceback or hang.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "addon"), str(ROOT / "tests" / "core"), str(ROOT / "tests" / "core" / "motion")]

from bvh_builders import build_skeleton, capture_bvh, small_bvh, smooth_pose  # noqa: E402
from test_bvh_fuzz import Mutator, _check_case  # noqa: E402  (the CI fuzz's mutations and check)


def _sources():
    for seed in range(30, 40):
        text, _ = capture_bvh(build_skeleton("poser", "T" if seed % 2 else "A", seed=seed),
                              smooth_pose(12, seed=seed), frame_time=1 / 120)
        yield seed, text
    yield 99, small_bvh(4)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bvh", type=int, default=2400, help="mutated BVHs in-process (default 2400)")
    parser.add_argument("--cli", type=int, default=60, help="of them through the CLI's convert (default 60)")
    args = parser.parse_args(argv)
    sources = list(_sources())
    per = -(-args.bvh // len(sources))
    outcomes, bad, slowest = Counter(), [], (0.0, "")
    cli_cases = []
    for seed, text in sources:
        for k, data in enumerate(Mutator(text, seed).cases(per)):
            t0 = time.perf_counter()
            try:
                outcomes[_check_case(data)] += 1
            except Exception as exc:            # an escape or a hang (the check's 2 s guard)
                bad.append(f"seed {seed} case {k}: {type(exc).__name__}: {str(exc)[:200]}")
            took = time.perf_counter() - t0
            if took > slowest[0]:
                slowest = (took, f"seed {seed} case {k} ({len(data)} bytes)")
            if len(cli_cases) < args.cli and k % max(1, per * len(sources) // max(args.cli, 1)) == 0:
                cli_cases.append(data)
    print(f"BVH in-process: {sum(outcomes.values())} cases {dict(outcomes)}; escapes or hangs: {len(bad)}; "
          f"slowest {slowest[0]:.2f} s ({slowest[1]})")
    for line in bad[:10]:
        print("  ", line)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "addon"))
    cli = Counter()
    with tempfile.TemporaryDirectory() as tmp:
        for k, data in enumerate(cli_cases):
            src, out = Path(tmp) / f"case{k}.bvh", Path(tmp) / f"case{k}.vmd"
            src.write_bytes(data)
            proc = subprocess.run([sys.executable, "-m", "machinedancing", "convert", str(src), "-o", str(out)],
                                  capture_output=True, text=True, env=env, timeout=120)
            clean = ("Traceback" not in proc.stderr and
                     (proc.returncode == 0 or (proc.returncode == 2 and len(proc.stderr.splitlines()) == 1)))
            cli["clean" if clean else "TRACEBACK"] += 1
            if not clean:
                bad.append(f"cli case {k}: exit {proc.returncode}: {proc.stderr[-300:]}")
        leftovers = [p.name for p in Path(tmp).iterdir() if "~md" in p.name]
    print(f"BVH through `convert`: {dict(cli)}; temporaries left: {len(leftovers)}")
    tests = ["tests/core/model/test_model.py::test_fifty_damaged_models_load_or_are_refused_in_one_line",
             "tests/core/music/test_beats.py::test_fifty_bad_beats_files_are_refused_in_one_line_or_read"]
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", *tests], cwd=ROOT,
                          env=dict(env, PYTHONPATH=f"{ROOT / 'addon'}{os.pathsep}{ROOT}"), capture_output=True,
                          text=True)
    print(f"50 damaged models, 50 bad beats files: {proc.stdout.strip().splitlines()[-1]}")
    return 1 if bad or leftovers or proc.returncode else 0


if __name__ == "__main__":
    sys.exit(main())
