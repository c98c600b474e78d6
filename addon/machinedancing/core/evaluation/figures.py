# SPDX-License-Identifier: GPL-3.0-or-later
"""The report's figures (PNG, matplotlib imported when drawn): vocabulary timeline, speed
against the beats, filmstrips of the methods."""
from __future__ import annotations

import math

import numpy as np

from . import metrics
from ..motion.skeleton import STANDARD
from .folds import Fold
from .protocol import _ROOT, BODY

__all__ = ["figure_vocabulary_timeline", "figure_speed_vs_beats", "figure_filmstrip"]


def _stick_segments() -> list[tuple[int, int]]:
    segs = []
    for j_body, j in enumerate(BODY):
        p = STANDARD.parents[j]
        if p >= 0 and p in BODY:
            segs.append((int(np.flatnonzero(BODY == p)[0]), j_body))
    return segs


def figure_vocabulary_timeline(path, fold: Fold, example: dict, result_fold: dict) -> None:
    """Per-bar vocabulary timeline over the beat grid: the model's choice, and the real dance's nearest vocabulary."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = fold.target
    grid = target.grid
    bars = np.asarray(target.bars)
    starts = np.asarray(grid.position_to_time(bars.astype(float)), dtype=float)
    ends = np.asarray(grid.position_to_time(bars.astype(float) + 1.0), dtype=float)
    rows = [("model", example.get("model").labels if example.get("model") is not None else None)]
    if example.get("_classified") is not None:
        rows.append(("real → nearest vocab.", example["_classified"]))
    k = int(max([np.max(r) for _, r in rows if r is not None] + [1])) + 1
    cmap = plt.get_cmap("tab20" if k <= 20 else "hsv", max(k, 2))
    fig, ax = plt.subplots(figsize=(12, 1.2 + 0.7 * len(rows)))
    for i, (name, labels) in enumerate(rows):
        if labels is None:
            continue
        y = len(rows) - 1 - i
        for s, e, v in zip(starts, ends, np.asarray(labels).reshape(-1)):
            ax.broken_barh([(s, e - s)], (y + 0.1, 0.8), facecolors=cmap(int(v) % cmap.N), edgecolor="white")
            if e - s > 0.9:
                ax.text((s + e) / 2, y + 0.5, str(int(v)), ha="center", va="center", fontsize=6)
    beats = np.asarray(grid.times)
    beats = beats[(beats >= starts[0]) & (beats <= ends[-1])]
    for b in beats:
        ax.axvline(b, color="0.85", lw=0.5, zorder=0)
    ax.set_yticks([len(rows) - 1 - i + 0.5 for i in range(len(rows))])
    ax.set_yticklabels([r[0] for r in rows])
    ax.set_xlim(starts[0], ends[-1])
    ax.set_xlabel("time (s); grey lines: beats")
    agree = ""
    if len(rows) == 2 and rows[0][1] is not None:
        agree = f"; model = real's nearest on {np.mean(np.asarray(rows[0][1]) == np.asarray(rows[1][1])):.0%} of bars"
    ax.set_title(f"{fold.name}: dance vocabulary per bar (seed 0){agree}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_speed_vs_beats(path, fold: Fold, example: dict, ctx_times, fps: float, bars_shown: int = 8) -> None:
    """Mean joint speed of each method over a few bars, against the music beats."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = fold.target
    grid = target.grid
    b0 = float(target.bars[min(1, target.bars.size - 1)])
    t0 = float(grid.position_to_time(b0))
    t1 = float(grid.position_to_time(min(b0 + bars_shown, float(target.bars[-1]) + 1.0)))
    keys = [k for k in ("real", "model", "model_sampled", "cut_and_paste", "retrieval") if k in example]
    fig, axes = plt.subplots(len(keys), 1, figsize=(12, 1.6 * len(keys)), sharex=True, squeeze=False)
    beats = np.asarray(grid.times)
    beats = beats[(beats >= t0) & (beats <= t1)]
    bar_lines = np.asarray(grid.position_to_time(np.arange(math.ceil(b0), math.floor(b0 + bars_shown) + 1)))
    bar_lines = bar_lines[(bar_lines >= t0 - 1e-9) & (bar_lines <= t1 + 1e-9)]
    for ax, key in zip(axes[:, 0], keys):
        r = example[key]
        speed = metrics.joint_speed(r.joints, fps)
        st = metrics.speed_times(r.joints.shape[0], fps, float(ctx_times[0]))
        sel = (st >= t0) & (st <= t1)
        ax.plot(st[sel], speed[sel], lw=1.0, color="C0")
        mb = metrics.motion_beats_bailando(r.joints, fps, start_time=float(ctx_times[0]))
        mb = mb[(mb >= t0) & (mb <= t1)]
        ax.plot(mb, np.interp(mb, st, speed), "v", color="C3", ms=4, label="motion beats")
        for b in beats:
            ax.axvline(b, color="0.75", lw=0.6)
        for b in bar_lines:
            ax.axvline(b, color="0.3", lw=1.0)
        ax.set_ylabel("u/s", fontsize=7)
        ax.set_xlim(t0, t1)
        ax.set_title(_LABELS.get(key, key), fontsize=8, loc="left")
    axes[-1, 0].set_xlabel("time (s); grey: beats, dark: bar lines; ▼ motion beats (Bailando)")
    fig.suptitle(f"{fold.name}: mean joint speed against the music beats (seed 0)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


_LABELS = {"real": "real dance", "model": "model (posterior mean)", "model_sampled": "model (sampled)",
           "cut_and_paste": "random cut-and-paste", "retrieval": "music retrieval"}


def figure_filmstrip(path, fold: Fold, example: dict, ctx_times, bars_shown: int = 2) -> None:
    """Front-view stick figures on every beat of a few bars, one row per method."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    target = fold.target
    grid = target.grid
    b0 = float(target.bars[min(2, target.bars.size - 1)])
    positions = b0 + np.arange(4 * bars_shown) / 4.0
    times = np.asarray(grid.position_to_time(positions))
    idx = np.clip(np.searchsorted(ctx_times, times), 0, len(ctx_times) - 1)
    keys = [k for k in ("real", "model", "model_sampled", "cut_and_paste", "retrieval") if k in example]
    segs = _stick_segments()
    fig, axes = plt.subplots(len(keys), len(idx), figsize=(1.1 * len(idx), 1.45 * len(keys)), squeeze=False)
    for row, key in enumerate(keys):
        joints = example[key].joints
        for col, i in enumerate(idx):
            ax = axes[row, col]
            p = joints[i]
            x = p[:, 0] - p[_ROOT, 0]
            for a, b in segs:
                ax.plot([x[a], x[b]], [p[a, 1], p[b, 1]], color="C0" if key == "real" else "C1", lw=1.5)
            ax.set_xlim(-9, 9)
            ax.set_ylim(-1, 21)
            ax.set_aspect("equal")
            ax.axis("off")
            if row == 0:
                ax.set_title(f"bar {int(positions[col])} beat {int(round(4 * (positions[col] % 1))) + 1}", fontsize=7)
            if col == 0:
                ax.set_ylabel(_LABELS.get(key, key), fontsize=7)
                ax.axis("on")
                ax.set_xticks([])
                ax.set_yticks([])
                for side in ax.spines.values():
                    side.set_visible(False)
    fig.suptitle(f"{fold.name}: poses on the beats (front view, seed 0)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
