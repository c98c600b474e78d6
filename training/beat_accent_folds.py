# SPDX-License-Identifier: GPL-3.0-or-later
"""Held-out folds of the report at several beat accents α (fold models trained once, then re-rendered).

    PYTHONPATH=addon python training/beat_accent_folds.py SEEDS alpha ...
"""
import json
import sys

from machinedancing.core.evaluation import folds, protocol

seeds = int(sys.argv[1])
alphas = [float(a) for a in sys.argv[2:]]
dances = folds.load_dances("training/manifest.toml")
cache = {}


def train(train, *, seed, n_vocab, n_music):
    key = (tuple(d.name for d in train), seed)
    if key not in cache:
        cache[key] = folds.default_train_model(train, seed=seed, n_vocab=n_vocab, n_music=n_music)
    return cache[key]


out = {}
for a in alphas:
    def trained_at(train_, *, seed, n_vocab, n_music, a=a):
        t = train(train_, seed=seed, n_vocab=n_vocab, n_music=n_music)
        t.model.beat_accent = a
        return t
    res = protocol.evaluate(dances, seeds=seeds, n_vocab=150, n_music=5, train_model=trained_at)
    row = {}
    for key in ("model", "model_sampled", "cut_and_paste", "retrieval", "real"):
        row[key] = {m: protocol.overall(res, key, m) for m in
                    ("fid_k", "fid_g", "ba_fact", "ba_bailando", "jerk_ratio", "skating",
                     "speed", "copies", "novelty")}
    ts = [f for f in res.folds if f["kind"] == "time split"]
    for f in ts:
        row["time_split:" + f["name"]] = {k: {m: protocol.method_stats(f, k, m)[0] for m in ("fid_k", "fid_g")}
                                          for k in ("model", "retrieval") if k in f["methods"]}
    out[a] = row
    print(json.dumps({a: row}, default=float), flush=True)
