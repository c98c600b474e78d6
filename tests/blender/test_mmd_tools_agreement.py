# SPDX-License-Identifier: GPL-3.0-or-later
"""Our VMD import against mmd_tools (../shared/tools), onto the same mmd_tools-imported model:
the same body where both solve the same thing (skips when mmd_tools or ../shared is absent)."""
import sys
from pathlib import Path

import numpy as np
import pytest

import bpy

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from benchmarks import mmd_tools_peer  # noqa: E402
from machinedancing.blender import vmd_import


@pytest.fixture(scope="module")
def peer(addon, tmp_path_factory):
    module, why = mmd_tools_peer.load()
    if module is None:
        pytest.skip(why)
    yield mmd_tools_peer.standard_model_pmx(tmp_path_factory.mktemp("pmx") / "standard.pmx")
    mmd_tools_peer.unload()


def _heads(obj, names, frames):
    out = []
    for f in frames:
        bpy.context.scene.frame_set(f)
        mw = obj.matrix_world
        out.append([tuple(mw @ obj.pose.bones[n].head) for n in names])
    return np.array(out)


def test_import_agrees_with_mmd_tools_on_its_model(scene, shared_mmd, peer):
    path = shared_mmd / "wavefile_v2.vmd"
    frames = list(range(1, 2800, 37))
    theirs = mmd_tools_peer.import_model(peer)
    mmd_tools_peer.import_vmd(path)
    names = ["首", "頭", "足首.L", "足首.R", "ひじ.L", "ひじ.R", "手首.L", "手首.R"]
    a = _heads(theirs, names, frames)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ours = mmd_tools_peer.import_model(peer)
    vmd_import.import_vmd(path, ours)
    b = _heads(ours, names, frames)
    d = np.linalg.norm(a - b, axis=-1)                   # metres
    # head and ankles (the IK goals): within 1 mm at every frame
    assert d[:, :4].max() < 1e-3, d[:, :4].max()
    # arms: within 1 mm at most frames, 1 cm at all.  mmd_tools gives a long turn the VMD's handles
    # on each quaternion component, which strays from MMD's slerp by millimetres at the hands; ours
    # follows the core's bake (MMD's playback) within 1 mm (test_vmd_io)
    assert np.median(d[:, 4:]) < 1e-3 and np.mean(d[:, 4:] < 1e-3) > 0.8 and d[:, 4:].max() < 1e-2


def test_an_ik_legged_generated_vmd_plays_in_mmd_tools_as_our_bake(scene, shared_mmd, peer, tmp_path):
    """The VMD `generate` writes (legs through 足ＩＫ / つま先ＩＫ, IK on) played by mmd_tools on its model:
    the ankles where the project's bake of the same file puts them, within 0.1 u at every frame
    (median 0.02 u)."""
    from machinedancing.core import pipeline
    from machinedancing.core.motion import bake, vmd_file
    from machinedancing.core.motion.skeleton import STANDARD

    dance = pipeline.generate_dance(shared_mmd / "wavefile_short.mp3",
                                    beats=ROOT / "training" / "wavefile_short.beats.txt")
    path = tmp_path / "generated.vmd"
    pipeline.write_dance_vmd(dance, path)
    frames = list(range(1, dance.pose.shape[0], 7))
    theirs = mmd_tools_peer.import_model(peer)
    mmd_tools_peer.import_vmd(path)
    got = _heads(theirs, ["足首.L", "足首.R"], frames) / 0.08                       # MMD units, Blender axes
    baked = bake.bake_motion(vmd_file.read_vmd(path), frames=np.array(frames, dtype=float) - 1.0)
    want = baked.joints[:, [STANDARD.index("左足首"), STANDARD.index("右足首")]][..., [0, 2, 1]]
    d = np.linalg.norm(got - want, axis=-1)
    assert d.max() <= 0.1 and np.median(d) <= 0.02, (d.max(), np.median(d))


def _generated_on_mmd_tools_model(peer, shared_mmd):
    """(the model as mmd_tools imports it, with a dance generated onto it at 30 fps, the song, the scene)."""
    from machinedancing.blender import markers
    from machinedancing.core import pipeline

    obj = mmd_tools_peer.import_model(peer)
    song = shared_mmd / "wavefile_short.mp3"
    grid = pipeline.generate_dance(song, beats=ROOT / "training" / "wavefile_short.beats.txt", plant=False).grid
    sc = bpy.context.scene
    sc.render.fps = 30
    settings = sc.machinedancing
    settings.music_source, settings.audio_file, settings.audio_start_frame = "FILE", str(song), 1
    settings.target = obj
    markers.grid_to_markers(sc, grid, time_zero_frame=1)
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    return obj, song, sc


def test_generate_dance_on_an_mmd_tools_model_keys_its_leg_ik(scene, shared_mmd, peer):
    """Generate Dance onto a model as mmd_tools imports it: its 足ＩＫ / つま先ＩＫ bones keyed and its
    IK constraints on (mmd_tools' own IK toggle too, which its VMD export reads); the ankles where the
    planted dance puts them (within the targets' 0.1 u key tolerance in the air)."""
    from machinedancing.blender import keyframes, markers
    from machinedancing.core import pipeline
    from machinedancing.core.motion.skeleton import STANDARD

    obj, song, sc = _generated_on_mmd_tools_model(peer, shared_mmd)
    curves = {(fc.data_path, fc.array_index): fc
              for fc in keyframes.action_fcurves(obj.animation_data.action, obj)}
    first, last = markers.marker_frame_range(sc)
    seconds = (last - first) / 30.0
    for side in "LR":
        for target in ("足ＩＫ", "つま先ＩＫ"):
            keys = len(curves[(f'pose.bones["{target}.{side}"].location', 0)].keyframe_points)
            assert 1.0 <= keys / seconds <= 8.0, keys / seconds        # the hand-made dances: 3.1-8.0 a second
            toggle = curves[(f'pose.bones["{target}.{side}"].mmd_ik_toggle', 0)]
            assert [kp.co[1] for kp in toggle.keyframe_points] == [1.0]
        for bone in ("ひざ", "足首"):
            fc = curves[(f'pose.bones["{bone}.{side}"].constraints["IK"].influence', 0)]
            assert [kp.co[1] for kp in fc.keyframe_points] == [1.0]
    dance = pipeline.generate_dance(song, beats=markers.markers_to_grid(sc, 1.0, 30.0))
    frames = list(range(first, last + 1, 5))
    got = _heads(obj, ["足首.L", "足首.R"], frames) / 0.08
    joints = STANDARD.joints_from_pose(np.asarray(dance.pose, dtype=float))
    want = joints[np.array(frames) - 1][:, [STANDARD.index("左足首"), STANDARD.index("右足首")]][..., [0, 2, 1]]
    d = np.linalg.norm(got - want, axis=-1)
    assert d.max() <= 0.11 and np.median(d) <= 0.02, (d.max(), np.median(d))


def test_direct_redo_on_an_mmd_tools_model_keeps_keys_outside(scene, shared_mmd, peer):
    """The panel's Direct part on a model as mmd_tools imports it (issue 22): Redo of bars 9-12 keys only
    the region from bar 8 to bar 13; every F-curve point outside it is the same point."""
    from machinedancing.blender import directing, keyframes

    obj, song, sc = _generated_on_mmd_tools_model(peer, shared_mmd)

    def points():
        return {(fc.data_path, fc.array_index): [(tuple(kp.co), tuple(kp.handle_left), tuple(kp.handle_right))
                                                 for kp in fc.keyframe_points]
                for fc in keyframes.action_fcurves(obj.animation_data.action, obj)}

    _, plan, _, zero = directing.read_direction(obj, motion=False)
    marked = plan.grid()                                  # the beat markers' grid (frames), as the plan keeps it
    start = [1.0 + float(marked.position_to_time(float(n + plan.first_bar - 1))) * 30.0 for n in (8, 9, 13, 14)]
    before = points()
    sc.use_preview_range = True
    sc.frame_preview_start, sc.frame_preview_end = int(start[1]) + 1, int(start[2]) - 1
    assert bpy.ops.machinedancing.direct_redo() == {"FINISHED"}
    after = points()
    lo, hi = np.ceil(start[0] - 1e-6), np.floor(start[3] + 1e-6)

    def outside(p):
        return {k: [q for q in v if not lo <= q[0][0] <= hi] for k, v in p.items()}
    assert outside(after) == outside(before)
    assert after != before
    new = directing.read_direction(obj, motion=False)[1]
    idx = [plan.index_of(n) for n in range(9, 13)]
    assert np.all(new.rendering.vocab[idx] != plan.rendering.vocab[idx])
