# SPDX-License-Identifier: GPL-3.0-or-later
"""How few keys MMD's curves could take for the bundled model's dances: an estimate (slow, ~1 min a song).

``python -m benchmarks.keyreduce_bound [song ...]`` (songs: wavefile_short and the four of
../shared/data/music; default all five).  Not a ``bench_`` module: ``build.py bench`` does
not run it.

MMD plays a rotation segment on the great circle through its two key values.  Relaxed
problem: every segment may choose both of its key values freely (neighbouring segments need
not agree) and any timing along the circle; a stretch of frames is then one segment when
some great circle passes within the tolerance (1°) of every frame's rotation.  That is
monotone (a sub-stretch of a feasible stretch is feasible), so the greedy longest stretch is
the relaxed problem's optimum: a lower bound on the keys of any keying that holds 1° at every
frame.  Whether a great circle fits is decided approximately (least-squares plane in R^4,
reweighted towards the worst frames, as Lawson's algorithm for the minimax fit), so the
figure is an estimate, not a proof.  The relaxation says nothing about the knees (hinges:
one circle, so only timing limits them) or the centre (per-channel easing): for those the
key reduction's own counts are added.  Printed: per bone keys per second, and the average
keys per bone per second of the estimate beside the key reduction's.
"""
from __future__ import annotations

import os
import sys

import numpy as np

from benchmarks.common import ROOT, shared_data_dir

HINGES = ("左ひざ", "右ひざ")
_REWEIGHTS = 12


def _circle_fits(q: np.ndarray, cos_half: float) -> bool:
    """Whether some great circle passes within the tolerance of every rotation ``q (n, 4)``."""
    w = np.ones(q.shape[0])
    for _ in range(_REWEIGHTS):
        _, _, vt = np.linalg.svd(q * np.sqrt(w)[:, None], full_matrices=False)
        near = np.linalg.norm(q @ vt[:2].T, axis=1)      # cos of each rotation's half-angle off the plane
        if np.all(near >= cos_half):
            return True
        miss = 1.0 - near
        w = w * (miss / miss.max() + 1e-3)
        w /= w.sum()
    return False


def _fewest_keys(q: np.ndarray, cos_half: float) -> int:
    """Keys of the greedy longest stretches (galloping search) over rotations ``q (T, 4)``."""
    T = q.shape[0]
    a, keys = 0, 1
    while a < T - 1:
        c, step = a + 1, 1
        while c + step < T and _circle_fits(q[a:c + step + 1], cos_half):
            c += step
            step *= 2
        while step > 1:
            step //= 2
            if c + step < T and _circle_fits(q[a:c + step + 1], cos_half):
                c += step
        a, keys = c, keys + 1
    return keys


def song_estimate(pose: np.ndarray, grid, rotation_deg: float = 1.0) -> dict[str, float]:
    """Keys per second per bone: the relaxed bound (rotations but the knees), the key
    reduction's (centre, knees), and under "estimate" / "reduction" the averages."""
    from machinedancing.core.motion import dance_keys, quat
    from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice

    seconds = (pose.shape[0] - 1) / 30.0
    reduced = dance_keys.reduce_pose(pose, fps=30.0, grid=grid)
    theirs = {n: f.shape[0] / seconds for n, f in zip(reduced.names, reduced.frames)}
    cos_half = float(np.cos(np.radians(rotation_deg) / 2.0))
    out = {}
    for k, name in enumerate(POSE_ROTATION_BONES):
        if name in HINGES:
            continue
        q = quat.make_continuous(quat.normalize(pose[:, pose_rotation_slice(k)]), axis=0)
        out[name] = _fewest_keys(q, cos_half) / seconds
    for name in theirs:
        out.setdefault(name, theirs[name])
    out["estimate"] = float(np.mean([out[n] for n in theirs]))
    out["reduction"] = reduced.keys_per_bone_per_second()
    return out


def main(argv: list[str]) -> int:
    from benchmarks.bench_keyreduce import SONGS, _bundled_dance

    data = shared_data_dir()
    if data is None:
        print("../shared/data is absent (set MACHINEDANCING_SHARED_DATA)")
        return 1
    os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    songs = {"wavefile_short": (data / "mmd" / "wavefile_short.mp3", ROOT / "training" / "wavefile_short.beats.txt")}
    songs.update({s: (data / "music" / f"{s}.ogg", data / "music" / f"{s}.beats.txt") for s in SONGS})
    for name in argv or list(songs):
        dance = _bundled_dance(*songs[name])
        figures = song_estimate(np.asarray(dance.pose, dtype=float), dance.grid)
        bones = " ".join(f"{n} {v:.1f}" for n, v in figures.items() if n not in ("estimate", "reduction"))
        print(f"{name}: estimate {figures['estimate']:.2f} keys per bone per second "
              f"(key reduction {figures['reduction']:.2f}); {bones}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
