# SPDX-License-Identifier: GPL-3.0-or-later
"""``convert IN.bvh -o OUT.vmd`` and ``bake IN.bvh``: FK keys for the 20 pose bones with IK off,
read back as the converter's poses; options and their bad values."""
import numpy as np
import pytest

from bvh_builders import write_capture
from machinedancing.core.motion import bake, quat, vmd, vmd_file
from machinedancing.core.cli import dispatch as cli
from machinedancing.core.motion.bvh_retarget import load_capture
from machinedancing.core.motion.skeleton import POSE_BONES, POSE_ROTATION_BONES, STANDARD, pose_rotation_slice


@pytest.fixture
def capture_file(tmp_path):
    return write_capture(tmp_path / "take.bvh", seed=2, frames=75)


def _max_rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    errs = [quat.angle_between(a[:, pose_rotation_slice(k)], b[:, pose_rotation_slice(k)]) for k in range(19)]
    return float(np.degrees(np.max(errs)))


def test_convert_writes_reduced_fk_keys_with_ik_off_that_play_back_as_the_capture(capture_file, tmp_path, capsys):
    out = tmp_path / "reduced.vmd"
    assert cli.main(["convert", str(capture_file), "-o", str(out)]) == 0
    assert "reduced within 1° and 0.02 units" in capsys.readouterr().out
    motion = vmd_file.read_vmd(out)
    duration = 74 / 60
    frames = np.arange(int(np.floor(duration * 30 + 1e-9)) + 1)
    assert sum(len(t.frames) for t in motion.bone_tracks().values()) < 20 * len(frames)
    baked = bake.bake_motion(motion, frames=frames.astype(float))
    expected = load_capture(capture_file).poses_at(frames / 30.0)
    assert _max_rotation_error_deg(np.asarray(baked.pose, float), expected) < 1.0 + 1e-3
    assert np.max(np.abs(baked.pose[:, :3] - expected[:, :3])) < 0.02 + 1e-4


def test_convert_every_frame_writes_fk_keys_with_ik_off_that_play_back_as_the_capture(capture_file, tmp_path,
                                                                                       capsys):
    out = tmp_path / "take.vmd"
    assert cli.main(["convert", str(capture_file), "-o", str(out), "--every-frame"]) == 0
    assert "wrote" in capsys.readouterr().out
    motion = vmd_file.read_vmd(out)
    tracks = motion.bone_tracks()
    assert set(tracks) == set(POSE_BONES)
    duration = 74 / 60
    frames = np.arange(int(np.floor(duration * 30 + 1e-9)) + 1)
    assert all(np.array_equal(t.frames, frames) for t in tracks.values())
    for chain in STANDARD.ik_chains:
        assert not motion.ik_enabled(chain.ik_bone, frames.astype(float)).any()
    baked = bake.bake_motion(motion)                                # IK off: the FK keys as they are
    expected = load_capture(capture_file).poses_at(frames / 30.0)
    assert _max_rotation_error_deg(np.asarray(baked.pose, float), expected) < 0.01
    np.testing.assert_allclose(baked.pose[:, :3], expected[:, :3], atol=1e-4)


def test_convert_at_another_rate_and_bake_of_a_bvh(capture_file, tmp_path):
    out = tmp_path / "take15.vmd"
    assert cli.main(["convert", str(capture_file), "-o", str(out), "--fps", "15", "--every-frame"]) == 0
    assert vmd_file.read_vmd(out).bone_tracks()["頭"].frames.shape[0] == 38   # resampled to VMD frames 0..37
    npz = tmp_path / "take.npz"
    assert cli.main(["bake", str(capture_file), "-o", str(npz), "--fps", "24"]) == 0
    with np.load(npz) as data:
        pose, joints, frames = data["pose"], data["joints"], data["frames"]
        assert pose.shape == (30, 79) and joints.shape == (30, 26, 3) and float(data["fps"]) == 24.0
        np.testing.assert_allclose(frames, np.arange(30) * 30 / 24)
        expected = load_capture(capture_file).poses_at(np.arange(30) / 24)
        assert _max_rotation_error_deg(pose.astype(float), expected) < 0.01
        np.testing.assert_allclose(joints, STANDARD.joints_from_pose(pose), atol=1e-3)


def test_a_joint_map_file_maps_names_the_matcher_does_not_know(capture_file, tmp_path):
    text = capture_file.read_text(encoding="utf-8")
    odd = {"hip": "Becken", "abdomen": "Bauch", "lShldr": "OberarmLinks", "rShldr": "OberarmRechts"}
    for a, b in odd.items():
        text = text.replace(f" {a}\n", f" {b}\n")
    renamed = tmp_path / "renamed.bvh"
    renamed.write_text(text, encoding="utf-8")
    out = tmp_path / "renamed.vmd"
    assert cli.main(["convert", str(renamed), "-o", str(out)]) == 2
    joint_map = tmp_path / "map.toml"
    joint_map.write_text('[bones]\nlower_body = "Becken"\nupper_body = "Bauch"\n"arm.L" = "OberarmLinks"\n'
                         '"右腕" = "OberarmRechts"\n', encoding="utf-8")
    assert cli.main(["convert", str(renamed), "-o", str(out), "--map", str(joint_map)]) == 0
    reference = tmp_path / "reference.vmd"
    assert cli.main(["convert", str(capture_file), "-o", str(reference)]) == 0
    a, b = bake.bake_motion(vmd_file.read_vmd(out)).pose, bake.bake_motion(vmd_file.read_vmd(reference)).pose
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("args,words", [
    (["--fps", "0"], "--fps 0 is not a sampling rate"),
    (["--fps", "nan"], "--fps nan is not a sampling rate"),
    (["--map", "missing.toml"], "joint map file not found"),
])
def test_convert_bad_options(capture_file, tmp_path, capsys, args, words):
    out = tmp_path / "x.vmd"
    assert cli.main(["convert", str(capture_file), "-o", str(out)] + args) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1 and not out.exists()


def test_convert_refuses_a_folder_as_output_before_reading(capture_file, tmp_path, capsys):
    assert cli.main(["convert", str(capture_file), "-o", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_bake_refuses_a_map_for_a_vmd(tmp_path, capsys):
    path = tmp_path / "d.vmd"
    vmd_file.write_vmd(vmd.VmdMotion.from_bone_tracks([vmd.BoneTrack.linear("頭", np.array([0, 30]),
                                                                       rotations=quat.identity((2,)))]), path)
    assert cli.main(["bake", str(path), "-o", str(tmp_path / "o.npz"), "--map", "m.toml"]) == 2
    assert "--map is for BVH captures" in capsys.readouterr().err


def test_convert_help_lists_the_options(capsys):
    with pytest.raises(SystemExit):
        cli.main(["convert", "--help"])
    out = capsys.readouterr().out
    assert all(w in out for w in ("IN.bvh", "--fps", "--map", "IK"))
    assert POSE_ROTATION_BONES


def test_convert_plant_feet_keys_the_legs_through_ik_with_the_feet_on_the_floor(capture_file, tmp_path, capsys):
    from machinedancing.core.motion import foot_contact

    out = tmp_path / "planted.vmd"
    assert cli.main(["convert", str(capture_file), "-o", str(out), "--plant-feet", "--every-frame"]) == 0
    assert "feet planted" in capsys.readouterr().out
    motion = vmd_file.read_vmd(out)
    assert {"左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ"} <= set(motion.bone_tracks())
    frames = np.arange(int(np.floor(74 / 60 * 30 + 1e-9)) + 1)
    for chain in STANDARD.ik_chains:
        assert motion.ik_enabled(chain.ik_bone, frames.astype(float)).all()
    baked = bake.bake_motion(motion)
    heights = foot_contact.sole_heights(foot_contact.sole_points(baked.joints))
    assert heights.min() >= -0.02 and heights.min(axis=1).max() <= 0.1      # the lowest sole on the floor
    expected = load_capture(capture_file).poses_at(frames / 30.0)
    upper = [POSE_ROTATION_BONES.index(n) for n in ("上半身", "上半身2", "首", "頭", "左腕", "右ひじ")]
    errs = [quat.angle_between(baked.pose[:, pose_rotation_slice(k)].astype(float), expected[:, pose_rotation_slice(k)])
            for k in upper]
    assert np.degrees(np.max(errs)) < 0.01                                   # the upper body as captured
