# SPDX-License-Identifier: GPL-3.0-or-later
"""generate --plan-out / --plan and the directing operations, run as a user would (issue 22's CLI
targets): on the real songs of ../shared/data/music with their reference beats, the plan replays
byte-identically; --redo 9-16 --seed 5 keeps every key outside bars 8-17 and changes bars 10-15;
--lock survives a redo of the whole song; the joins are as smooth as inside.  Bad plans: one line,
exit 2, nothing written."""
import json

import numpy as np
import pytest

from machinedancing.core import directing
from machinedancing.core.evaluation import direct_measures as dm
from machinedancing.core.model.dance_plan import read_plan
from machinedancing.core.motion import vmd_file

import choreography
from test_cli_model import assert_clear_failure, run

SONGS = ("armygeddon", "chaos_god", "internal_degeneration", "mutilated_mime")


def region(plan, first_bar: int, last_bar: int) -> tuple[int, int]:
    """Frames from the start of bar first − 1 to the end of bar last + 1 (bar numbers as the markers)."""
    return directing.region_frames(plan.grid(), first_bar + plan.first_bar - 1, last_bar + plan.first_bar - 1,
                                   directing.song_frames(plan))


def joints(path, plan):
    return dm.baked_joints(vmd_file.read_vmd(path), directing.song_frames(plan))


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_direct")
    choreography.trained()[0].save(d / "model.npz")
    y, sr, grid = choreography.song(choreography.arrangement(16, seed=2), 120.0, seed=2)
    choreography.write_song_wav(d / "song.wav", y, sr)
    choreography.write_beats(d / "song.beats.txt", grid)
    choreography.write_song_wav(d / "other.wav", y[::-1].copy(), sr)
    proc = run("generate", d / "song.wav", "--beats", d / "song.beats.txt", "-m", d / "model.npz", "-o",
               d / "dance.vmd", "--plan-out", d / "plan.json", "-q")
    assert proc.returncode == 0, proc.stderr
    return d


def test_plan_replays_byte_identically_and_bad_plans_fail_in_one_line(small, tmp_path):
    d = small
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "--plan", d / "plan.json", "-o", tmp_path / "again.vmd")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "again.vmd").read_bytes() == (d / "dance.vmd").read_bytes()
    text = (d / "plan.json").read_text()
    (tmp_path / "cut.json").write_text(text[:200])
    data = json.loads(text)
    data["model"]["sha256"] = "0" * 64
    (tmp_path / "other_model.json").write_text(json.dumps(data))
    for plan, audio, words in ((tmp_path / "cut.json", d / "song.wav", ("cut.json", "not JSON")),
                               (d / "plan.json", d / "other.wav", ("another song",)),
                               (tmp_path / "other_model.json", d / "song.wav", ("another model",)),
                               (tmp_path / "none.json", d / "song.wav", ("no such plan",))):
        for extra in ((), ("--redo", "3-4")):
            out = tmp_path / "x.vmd"
            proc = run("generate", audio, "-m", d / "model.npz", "--plan", plan, "-o", out, *extra)
            assert_clear_failure(proc, *words)
            assert not out.exists()
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "--redo", "3-4", "-o", tmp_path / "x.vmd")
    assert_clear_failure(proc, "--plan")
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "--plan", d / "plan.json", "--redo", "3-99",
               "-o", tmp_path / "x.vmd", "--previous", d / "dance.vmd")
    assert_clear_failure(proc, "bar 99 is not in the song")
    assert not (tmp_path / "x.vmd").exists()


def test_operations_from_the_command_line(small, tmp_path):
    d = small
    common = ("-m", d / "model.npz", "--plan", tmp_path / "plan.json", "-o", tmp_path / "dance.vmd")
    (tmp_path / "plan.json").write_bytes((d / "plan.json").read_bytes())
    (tmp_path / "dance.vmd").write_bytes((d / "dance.vmd").read_bytes())
    proc = run("generate", d / "song.wav", "--plan", tmp_path / "plan.json", "-m", d / "model.npz", "--candidates", "5")
    assert proc.returncode == 0 and "vocabulary" in proc.stdout, proc.stderr
    listed = [int(line.split()[2]) for line in proc.stdout.splitlines() if line.strip()[:1].isdigit()]
    assert len(set(listed)) == len(listed) >= 2
    for op in (("--lock", "1-2"), ("--copy", "3-4:9"), ("--mirror", "5-6"), ("--set", f"7={listed[1]}"),
               ("--redo", "all")):
        proc = run("generate", d / "song.wav", *common, *op)
        assert proc.returncode == 0, (op, proc.stderr)
    plan = read_plan(tmp_path / "plan.json")
    original = read_plan(d / "plan.json")
    locked = [plan.index_of(n) for n in (1, 2)]
    assert plan.locked[locked].all()
    assert np.array_equal(plan.rendering.vocab[locked], original.rendering.vocab[locked])
    proc = run("generate", d / "song.wav", *common, "--mirror", "1")
    assert_clear_failure(proc, "bar 1 is locked", "--unlock 1")


def test_an_operation_writes_the_dance_and_its_plan_or_neither(small, tmp_path):
    """The edited VMD and its plan are a pair (issue 23's rule): when the plan cannot be written, the
    old VMD stays, so the next operation still splices the dance its plan describes."""
    d = small
    (tmp_path / "dance.vmd").write_bytes((d / "dance.vmd").read_bytes())
    (tmp_path / "file").write_text("not a folder")
    proc = run("generate", d / "song.wav", "-m", d / "model.npz", "--plan", d / "plan.json", "-o",
               tmp_path / "dance.vmd", "--plan-out", tmp_path / "file" / "plan.json", "--mirror", "5-6")
    assert_clear_failure(proc, "plan.json")
    assert (tmp_path / "dance.vmd").read_bytes() == (d / "dance.vmd").read_bytes()
    proc = run("generate", d / "song.wav", "--beats", d / "song.beats.txt", "-m", d / "model.npz", "-o",
               tmp_path / "new.vmd", "--plan-out", tmp_path / "file" / "plan.json")
    assert_clear_failure(proc, "plan.json")
    assert not (tmp_path / "new.vmd").exists()


@pytest.mark.parametrize("name", SONGS)
def test_real_songs_plan_redo_and_lock(shared_data, tmp_path, name):
    music = shared_data / "music"
    song, beats = music / f"{name}.ogg", music / f"{name}.beats.txt"
    dance, plan_path = tmp_path / "dance.vmd", tmp_path / "plan.json"
    proc = run("generate", song, "--beats", beats, "-o", dance, "--plan-out", plan_path, "-q")
    assert proc.returncode == 0, proc.stderr
    first_bytes = dance.read_bytes()
    proc = run("generate", song, "--plan", plan_path, "-o", tmp_path / "again.vmd", "-q")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "again.vmd").read_bytes() == first_bytes                   # --plan replays
    plan = read_plan(plan_path)
    proc = run("generate", song, "--plan", plan_path, "-o", tmp_path / "redo.vmd", "--previous", dance,
               "--redo", "9-16", "--seed", "5")
    assert proc.returncode == 0, proc.stderr
    first, last = region(plan, 9, 16)
    old, new = vmd_file.read_vmd(dance), vmd_file.read_vmd(tmp_path / "redo.vmd")
    assert dm.keys_outside(new, first, last) == dm.keys_outside(old, first, last)   # outside bars 8-17
    ja, jb = joints(dance, plan), joints(tmp_path / "redo.vmd", plan)
    bars = np.arange(10, 16) + plan.first_bar - 1
    change = dm.bar_change(ja, jb, plan.grid(), bars)
    assert np.sum(change > 0.3) >= 4, change                                      # bars 10-15 changed
    joins, inside = dm.splice_jerk(jb, plan.grid(), 9 + plan.first_bar - 1, 16 + plan.first_bar - 1)
    assert joins / inside <= 1.5, (joins, inside)
    # --lock 1-8, then a redo of the whole song: bars 1-8 keep their moves, bars 2-7 every key
    proc = run("generate", song, "--plan", plan_path, "-o", dance, "--lock", "1-8")
    assert proc.returncode == 0 and dance.read_bytes() == first_bytes, proc.stderr
    proc = run("generate", song, "--plan", plan_path, "-o", tmp_path / "all.vmd", "--previous", dance,
               "--redo", "all")
    assert proc.returncode == 0, proc.stderr
    after = read_plan(plan_path)
    kept = np.arange(plan.index_of(1), plan.index_of(8) + 1)
    assert np.array_equal(after.rendering.vocab[kept], plan.rendering.vocab[kept])
    assert np.mean(after.rendering.vocab[kept[-1] + 1:] != plan.rendering.vocab[kept[-1] + 1:]) > 0.5
    lo, hi = region(plan, 3, 3)[0], region(plan, 9, 9)[0]                         # start of bar 2 .. of bar 8
    everything = vmd_file.read_vmd(tmp_path / "all.vmd")

    def inner(motion):
        return {k: v for k, v in dm.keys_outside(motion, -1, -1).items() if lo < k[1] < hi}
    assert inner(everything) == inner(old) and len(inner(old)) > 100
