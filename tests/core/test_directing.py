# SPDX-License-Identifier: GPL-3.0-or-later
"""Directing a dance bar by bar (issue 22): the plan file, and each operation's contract on a
synthetic song and model: keys outside the region identical, inside changed, locks kept, a copy
equal to its source, a mirror its mirror image, alternatives that differ, a user's edit kept."""
import json

import numpy as np
import pytest

from machinedancing.core import directing, pipeline
from machinedancing.core.evaluation import direct_measures as dm
from machinedancing.core.evaluation.structure_measures import bar_windows
from machinedancing.core.model import bar_rendering
from machinedancing.core.model.dance_plan import PlanFileError, file_digest, read_plan, write_plan
from machinedancing.core.motion import vmd_file
from machinedancing.core.motion.skeleton import mirrored_pose

import choreography


@pytest.fixture(scope="module")
def song(tmp_path_factory):
    """(folder, model, plan, the VMD's bytes, SongMusic) of a 24-bar synthetic song."""
    d = tmp_path_factory.mktemp("direct")
    model = choreography.trained()[0]
    model.save(d / "model.npz")
    model = pipeline.resolve_model(d / "model.npz")
    y, sr, grid = choreography.song(choreography.arrangement(24, seed=3), 120.0, seed=3)
    choreography.write_song_wav(d / "song.wav", y, sr)
    dance = pipeline.generate_dance(d / "song.wav", beats=grid, model=model)
    settings = directing.settings_of(seed=0, variation=0.0, beat_accent=dance.beat_accent)
    plan = directing.plan_of_dance(dance, model, file_digest(d / "song.wav"), settings)
    pipeline.write_dance_vmd(dance, d / "dance.vmd")
    music = directing.SongMusic.of_file(d / "song.wav", plan, model)
    return d, model, plan, (d / "dance.vmd").read_bytes(), music


def _vmd(data: bytes, tmp_path, name="x.vmd"):
    (tmp_path / name).write_bytes(data)
    return vmd_file.read_vmd(tmp_path / name)


def _region_frames(plan, lo, hi):
    return directing.region_frames(plan.grid(), int(plan.bars[lo]), int(plan.bars[hi]), directing.song_frames(plan))


def _joints(motion, plan):
    return dm.baked_joints(motion, directing.song_frames(plan))


def test_plan_round_trip_dances_the_same(song, tmp_path):
    d, model, plan, data, _ = song
    write_plan(plan, tmp_path / "plan.json")
    back = read_plan(tmp_path / "plan.json")
    assert back.to_json() == plan.to_json()
    again = directing.dance_of_plan(d / "song.wav", back, model)
    pipeline.write_dance_vmd(again, tmp_path / "again.vmd")
    assert (tmp_path / "again.vmd").read_bytes() == data


def test_plan_of_another_song_model_or_damaged_is_refused(song, tmp_path):
    d, model, plan, _, _ = song
    write_plan(plan, tmp_path / "plan.json")
    text = (tmp_path / "plan.json").read_text()
    (tmp_path / "cut.json").write_text(text[: len(text) // 2])
    data = json.loads(text)
    data["version"] = 99
    (tmp_path / "v99.json").write_text(json.dumps(data))
    data = json.loads(text)
    data["bars"][3][1] = "x"
    (tmp_path / "bad_bar.json").write_text(json.dumps(data))
    for name, word in (("cut.json", "not JSON"), ("v99.json", "version 99"), ("bad_bar.json", "not a usable")):
        with pytest.raises(PlanFileError, match=word):
            read_plan(tmp_path / name)
    with pytest.raises(PlanFileError, match="another song"):
        plan.check_song("0" * 64)
    other = choreography.trained()[0]
    other.metadata = dict(other.metadata, note="another")
    with pytest.raises(PlanFileError, match="another model"):
        plan.check_model(other)


def test_redo_keeps_every_key_outside_and_changes_the_bars(song, tmp_path):
    _, model, plan, data, music = song
    old = _vmd(data, tmp_path)
    lo, hi = directing.parse_range("9-16", plan)
    new_plan = directing.redo(plan, music, lo, hi, seed=5)
    assert np.all(new_plan.rendering.vocab[lo:hi + 1] != plan.rendering.vocab[lo:hi + 1])
    assert np.array_equal(new_plan.rendering.vocab[:lo], plan.rendering.vocab[:lo])
    assert np.array_equal(new_plan.rendering.vocab[hi + 1:], plan.rendering.vocab[hi + 1:])
    new = directing.splice(old, plan, new_plan, model)
    first, last = _region_frames(plan, lo, hi)
    assert dm.keys_outside(new, first, last) == dm.keys_outside(old, first, last)
    change = dm.bar_change(_joints(old, plan), _joints(new, plan), plan.grid(), plan.bars[lo - 3:hi + 4])
    assert np.all(change[:2] < 1e-4) and np.all(change[-2:] < 1e-4)        # two bars either side: as they were
    assert np.sum(change[4:10] > 0.3) >= 4                                  # bars 10-15 danced anew
    # again: the next alternative, unlike both
    third = directing.redo(new_plan, music, lo, hi, seed=5)
    assert np.all(third.rendering.vocab[lo:hi + 1] != new_plan.rendering.vocab[lo:hi + 1])
    assert len(third.history["9-16"]) == 3


def test_lock_survives_a_redo_of_the_whole_song(song, tmp_path):
    _, model, plan, data, music = song
    old = _vmd(data, tmp_path)
    lo, hi = directing.parse_range("1-8", plan)
    locked = directing.set_lock(plan, lo, hi, True)
    everything = directing.redo(locked, music, *directing.parse_range("all", plan))
    assert np.array_equal(everything.rendering.vocab[lo:hi + 1], plan.rendering.vocab[lo:hi + 1])
    assert np.any(everything.rendering.vocab[hi + 1:] != plan.rendering.vocab[hi + 1:])
    new = directing.splice(old, locked, everything, model)
    # bar 0 (the bars before Bar 1) is redone too, and its region ends with bar 1: bars 2-7 keep every key
    grid = plan.grid()
    start, end = (int(grid.position_to_time(float(plan.bars[i])) * 30) for i in (lo + 1, hi))
    def inner(motion):
        return {k: v for k, v in dm.keys_outside(motion, -1, -1).items() if start <= k[1] < end}
    assert inner(new) == inner(old) and len(inner(old)) > 50
    change = dm.bar_change(_joints(old, plan), _joints(new, plan), plan.grid(), plan.bars[lo + 1:hi])
    assert np.all(change < 1e-4), change                                  # bars 2-7 as they were
    with pytest.raises(Exception, match="locked"):
        directing.mirror_bars(locked, lo, lo)



def test_locked_bars_and_changed_runs_are_named_by_bar_number(song):
    _, _, plan, _, _ = song
    locked = directing.set_lock(plan, *directing.parse_range("3-5", plan), True)
    locked = directing.set_lock(locked, *directing.parse_range("9", plan), True)
    assert directing.locked_runs(locked) == [(3, 5), (9, 9)]
    assert directing.bar_runs_text(directing.locked_runs(locked)) == "3–5, 9"
    assert directing.bar_runs_text([]) == ""

def test_copy_is_its_source_and_mirror_its_mirror_image(song, tmp_path):
    _, model, plan, data, _ = song
    old = _vmd(data, tmp_path)
    lo, hi = directing.parse_range("3-6", plan)
    dest, _ = directing.parse_range("15", plan)
    copied = directing.copy_bars(plan, lo, hi, dest)
    new = directing.splice(old, plan, copied, model)
    first, last = _region_frames(plan, dest, dest + hi - lo)
    assert dm.keys_outside(new, first, last) == dm.keys_outside(old, first, last)
    joints = _joints(new, plan)
    grid = plan.grid()
    src = bar_windows(joints, grid, plan.bars[lo + 1:hi])
    dst = bar_windows(joints, grid, plan.bars[dest + 1:dest + hi - lo])
    assert np.linalg.norm(src - dst, axis=-1).mean() < 0.05               # the inner bars: the same dance
    mirrored = directing.mirror_bars(plan, lo, hi)
    s = plan.settings
    f0, f1 = _region_frames(plan, lo + 1, lo + 1)
    plain = bar_rendering.render_span(model, plan.rendering, plan.bars, grid, f0, f1, fps=30.0,
                                      accent=s["beat_accent"], variation=0.0)
    image = bar_rendering.render_span(model, mirrored.rendering, plan.bars, grid, f0, f1, fps=30.0,
                                      accent=s["beat_accent"], variation=0.0)
    mid = slice((f1 - f0) // 3, 2 * (f1 - f0) // 3)                       # bar lo + 1, inside the mirrored run
    np.testing.assert_allclose(np.abs(image[mid]), np.abs(mirrored_pose(plain[mid])), atol=1e-9)
    twice = directing.mirror_bars(mirrored, lo, hi)
    assert directing.changed_runs(plan.rendering, twice.rendering) == []


def test_alternatives_differ_and_set_dances_the_chosen_one(song, tmp_path):
    _, model, plan, data, music = song
    index, _ = directing.parse_range("12", plan)
    ranked = directing.candidates(plan, music, index)
    vocabs = [c.vocab for c in ranked]
    assert len(set(vocabs)) == len(vocabs) >= 2
    assert all(a.total >= b.total for a, b in zip(ranked, ranked[1:]))
    choice = next(v for v in vocabs if v != plan.rendering.vocab[index])
    chosen = directing.set_vocabulary(plan, index, choice, model)
    assert chosen.rendering.vocab[index] == choice
    assert directing.changed_runs(plan.rendering, chosen.rendering) == [(index, index)]
    with pytest.raises(Exception, match="not one the model dances"):
        directing.set_vocabulary(plan, index, 10 ** 6, model)


def test_each_alternative_has_a_thumbnail_of_its_mean_pose(song):
    from machinedancing.core.motion import pose_picture

    _, model, plan, _, music = song
    ranked = directing.candidates(plan, music, directing.parse_range("12", plan)[0])
    pictures = [directing.move_picture(model, c.vocab) for c in ranked[:3]]
    t = model.grid_t[0] + np.asarray(directing.PICTURE_TIMES) * (model.grid_t[-1] - model.grid_t[0])
    np.testing.assert_array_equal(pictures[0], pose_picture.stick_figure(model.window_poses(ranked[0].vocab, t)))
    assert all((p[..., 3] > 0.5).mean() > 0.02 for p in pictures)
    assert np.abs(pictures[0][..., 3] - pictures[1][..., 3]).mean() > 0.005    # different moves, different pictures


def test_a_users_edit_outside_the_range_survives(song, tmp_path):
    _, model, plan, data, music = song
    old = _vmd(data, tmp_path)
    bones = np.array(old.bones)
    names = old.bone_names()
    lo, hi = directing.parse_range("9-12", plan)
    first, last = _region_frames(plan, lo, hi)
    edited = next(i for i, n in enumerate(names) if n == "右腕" and bones["frame"][i] > last + 30)
    bones["rotation"][edited] = [0.0, 0.0, 0.5, 0.8660254]
    old = old.__class__(**{**old.__dict__, "bones": bones})
    new = directing.splice(old, plan, directing.redo(plan, music, lo, hi), model)
    assert dm.keys_outside(new, first, last) == dm.keys_outside(old, first, last)
    assert ("右腕", int(bones["frame"][edited])) in dm.keys_outside(new, first, last)


def test_splice_joins_are_as_smooth_as_the_dance_was(song, tmp_path):
    _, model, plan, data, music = song
    old = _vmd(data, tmp_path)
    lo, hi = directing.parse_range("9-16", plan)
    new = directing.splice(old, plan, directing.redo(plan, music, lo, hi, seed=5), model)
    joins, inside = dm.splice_jerk(_joints(new, plan), plan.grid(), int(plan.bars[lo]), int(plan.bars[hi]))
    own_joins, own_inside = dm.splice_jerk(_joints(old, plan), plan.grid(), int(plan.bars[lo]), int(plan.bars[hi]))
    # the synthetic motifs jerk on their own where the fades fall (the old dance: 3.2 x its inside there);
    # the splice adds nothing to it (the real songs' ratio itself is tested in cli/test_cli_direct.py)
    assert joins <= 1.5 * own_joins, (joins, own_joins)
