# SPDX-License-Identifier: GPL-3.0-or-later
"""Which training dances a model's generated bars come from (docs/ARCHITECTURE.md, "The FID miss").

    PYTHONPATH=addon python training/vocabulary_sources.py [MANIFEST] [SONG_DIR]

Trains the manifest's model in memory (a model file keeps no training labels; the bundled
manifest takes about a minute), then prints, per training dance, how many of its windows sit in
vocabularies generation may use, and, for every song of the manifest and of SONG_DIR (default
../shared/data/music) that has a NAME.beats.txt, the share of the generated bars each training
dance makes (a bar of vocabulary v counts each dance by its share of v's members).
"""
import collections
import sys
from pathlib import Path

import numpy as np

from machinedancing.core import manifest as manifest_mod, pipeline
from machinedancing.core.evaluation.song_checks import song_cases


def main() -> None:
    source = sys.argv[1] if len(sys.argv) > 1 else "training/manifest.toml"
    song_dir = Path(sys.argv[2] if len(sys.argv) > 2 else "../shared/data/music")
    model, _ = pipeline.train(source)
    labels = model.training_labels
    generated = model.generated_vocabularies
    print(f"{model.n_vocab} vocabularies, {int(generated.sum())} generated")
    for name, v in zip(labels.names, labels.vocab):
        print(f"  {name:24s} {v.size:4d} windows, {int(np.sum(generated[v])):4d} in generated vocabularies")
    cases = [(s.audio.stem, s.audio, s.beats_file) for s in manifest_mod.read_manifest(source).dances
             if s.audio is not None and s.beats_file is not None]
    if song_dir.is_dir():
        cases += [(c.name, c.audio, c.beats) for c in song_cases(song_dir)]
    for name, audio, beats in cases:
        dance = pipeline.generate_dance(audio, beats=beats, model=model)
        share = collections.Counter()
        for v in dance.vocab:
            members = {n: int(np.sum(lab == v)) for n, lab in zip(labels.names, labels.vocab)}
            total = sum(members.values())
            share.update({n: c / total for n, c in members.items() if c})
        print(f"{name:24s} {dance.vocab.size:4d} bars: "
              + ", ".join(f"{n} {c / dance.vocab.size:.0%}" for n, c in share.most_common()))


if __name__ == "__main__":
    main()
