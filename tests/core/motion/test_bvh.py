# SPDX-License-Identifier: GPL-3.0-or-later
"""The BVH reader: hierarchy, channel orders, frames; every bad input is one clear line (exit 2)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bvh_builders import bvh_text, small_bvh
from machinedancing.core.cli import dispatch as cli
from machinedancing.core.motion.bvh import parse_bvh, read_bvh
from machinedancing.core.cli.mocap import is_bvh_file
from machinedancing.core.errors import BvhFormatError


def test_small_file_reads_its_hierarchy_channels_and_frames():
    m = parse_bvh(small_bvh(3), "small.bvh")
    assert m.names == ("root", "child") and m.parents.tolist() == [-1, 0]
    np.testing.assert_allclose(m.offsets, [[0, 1, 0], [0, 0.5, 0]])
    assert m.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    assert m.channel_start.tolist() == [0, 6]
    assert np.isnan(m.end_sites[0]).all() and np.allclose(m.end_sites[1], [0, 0.3, 0])
    assert m.num_frames == 3 and m.frame_time == pytest.approx(1 / 30, abs=1e-8)
    np.testing.assert_allclose(m.values, np.arange(27).reshape(3, 9) * 0.5, atol=1e-9)
    np.testing.assert_allclose(m.rest_positions(), [[0, 1, 0], [0, 1.5, 0]])


def test_rotations_compose_in_the_written_order_and_positions_replace_the_offset():
    """Each joint's own CHANNELS order (the root's differs from the others' in the shared files)."""
    angles = np.array([[10.0, -35.0, 60.0, 25.0, 5.0, -40.0]])
    text = bvh_text(["hip", "abdomen"], np.array([-1, 0]), np.array([[0.5, 0.0, -0.25], [0.0, 0.2, 0.0]]),
                    [["Yposition", "Zrotation", "Yrotation", "Xrotation"], ["Zrotation", "Xrotation", "Yrotation"]],
                    [None, np.array([0, 0.1, 0])], np.array([[0.9, *angles[0, :3], *angles[0, 3:]]]), 0.01)
    m = parse_bvh(text)
    rot, pos = m.local_transforms(m.values)
    np.testing.assert_allclose(rot[0, 0], Rotation.from_euler("ZYX", angles[0, :3], degrees=True).as_quat(), atol=1e-9)
    np.testing.assert_allclose(rot[0, 1], Rotation.from_euler("ZXY", angles[0, 3:], degrees=True).as_quat(), atol=1e-9)
    np.testing.assert_allclose(pos[0, 0], [0.5, 0.9, -0.25])   # Yposition replaces the offset's y only
    wpos, _ = m.forward_kinematics(rot, pos)
    expected = pos[0, 0] + Rotation.from_euler("ZYX", angles[0, :3], degrees=True).apply([0.0, 0.2, 0.0])
    np.testing.assert_allclose(wpos[0, 1], expected, atol=1e-9)


def test_sampling_between_frames_interpolates_and_holds_at_the_ends():
    text = bvh_text(["r"], np.array([-1]), np.zeros((1, 3)), [["Xposition", "Yposition", "Zposition", "Zrotation"]],
                    [np.array([0, 1.0, 0])], np.array([[0.0, 0, 0, 0.0], [2.0, 0, 0, 90.0]]), 0.5)
    m = parse_bvh(text)
    rot, pos = m.sample(np.array([-1.0, 0.0, 0.25, 0.5, 3.0]))
    np.testing.assert_allclose(pos[:, 0, 0], [0.0, 0.0, 1.0, 2.0, 2.0])
    np.testing.assert_allclose(np.degrees(2 * np.arctan2(rot[:, 0, 2], rot[:, 0, 3])), [0, 0, 45, 90, 90], atol=1e-9)


def test_exporter_variants_read():
    """Blender's exporter: a CHANNELS 0 dummy root; names with spaces; a repeated name; braces on
    the name line; a Shift-JIS (cp932) name from a Japanese tool; CRLF line ends."""
    text = ("HIERARCHY\r\nROOT __0\r\n{\r\n OFFSET 0 0 0\r\n CHANNELS 0\r\n JOINT Left Arm {\r\n  OFFSET 1 0 0\r\n"
            "  CHANNELS 3 Xrotation Yrotation Zrotation\r\n  JOINT 左腕\r\n  {\r\n   OFFSET 1 0 0\r\n"
            "   CHANNELS 3 Zrotation Xrotation Yrotation\r\n   End Site {\r\n    OFFSET 1 0 0\r\n   }\r\n  }\r\n }\r\n"
            " JOINT 左腕\r\n {\r\n  OFFSET -1 0 0\r\n  CHANNELS 3 Zrotation Xrotation Yrotation\r\n  End Site\r\n"
            "  {\r\n   OFFSET -1 0 0\r\n  }\r\n }\r\n}\r\nMOTION\r\nFrames: 1\r\nFrame Time: 0.04\r\n"
            + " ".join(["0"] * 9) + "\r\n")
    m = parse_bvh(text.encode("cp932"), "jp.bvh")
    assert m.names == ("__0", "Left Arm", "左腕", "左腕.001")
    assert m.channels[0] == () and m.values.shape == (1, 9)
    assert m.parents.tolist() == [-1, 0, 1, 0]


@pytest.mark.parametrize("name,text,pattern", [
    ("empty", "", r"line|the file is empty"),
    ("blank", " \n\n", r"the file is empty"),
    ("not bvh", "Vocaloid Motion Data 0002\n", r"not a BVH file \(it does not start with HIERARCHY\)"),
    ("truncated motion", small_bvh(3)[:-30], r"holds 2 complete frame\(s\) of the 3 'Frames:' declares"),
    ("frame count too large", small_bvh(3).replace("Frames: 3", "Frames: 400000000"),
     r"holds 3 complete frame\(s\) of the 400000000 .* set 'Frames: 3'"),
    ("no channels", small_bvh(2).replace("\tCHANNELS 3 Zrotation Xrotation Yrotation\n", ""),
     r"line 13: joint child \(line 6\) has no CHANNELS line"),
    ("non-number in frames", small_bvh(2).replace("4.0000", "4.0x00"),
     r"line 1[0-9]: frame data must be finite numbers below 1e\+09, got '4.0x00'"),
    ("nan in frames", small_bvh(2).replace("4.0000", "nan"), r"frame data must be finite numbers .*got 'nan'"),
    ("huge value", small_bvh(2).replace("4.0000", "1e300"), r"frame data must be finite numbers below 1e\+09"),
    ("non-number offset", small_bvh(2).replace("OFFSET 0.0000 0.5000", "OFFSET 0.0000 half"),
     r"line 8: OFFSET values must be numbers"),
    ("bad frame count", small_bvh(2).replace("Frames: 2", "Frames: two"), r"'Frames:' must be a whole number"),
    ("zero frames", small_bvh(2).replace("Frames: 2", "Frames: 0"), r"the capture has no frames"),
    ("bad frame time", small_bvh(2).replace("Frame Time: 0.03333333", "Frame Time: -1"),
     r"'Frame Time:' must be seconds per frame from 0.0001 to 10"),
    ("no motion", small_bvh(2).split("MOTION")[0], r"the file ends before its MOTION block"),
    ("unclosed", small_bvh(2).replace("\t}\n}\nMOTION", "\t}\nMOTION"), r"MOTION before the hierarchy is closed"),
    ("unknown channel", small_bvh(2).replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation"),
     r"line 5: unknown channel 'Wrotation' for joint root"),
    ("channel count", small_bvh(2).replace("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation"),
     r"CHANNELS says 4 channels but names 3"),
    ("joint outside root", "HIERARCHY\nJOINT a\n{\n}\n", r"JOINT a is outside any ROOT block"),
])
def test_bad_input_is_one_line_naming_the_file_and_line(tmp_path, name, text, pattern):
    path = tmp_path / "bad.bvh"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(BvhFormatError, match=pattern) as info:
        read_bvh(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path))


def test_a_folder_and_a_missing_file(tmp_path):
    with pytest.raises(BvhFormatError, match=r"is a folder, not a BVH file"):
        read_bvh(tmp_path)
    with pytest.raises(BvhFormatError, match=r"no such file"):
        read_bvh(tmp_path / "missing.bvh")


@pytest.mark.parametrize("command", ["convert", "bake"])
@pytest.mark.parametrize("case", ["empty", "truncated", "no channels", "non-number", "directory"])
def test_cli_reports_bad_bvh_in_one_line_exit_2_and_writes_nothing(tmp_path, capsys, command, case):
    path = tmp_path / "bad.bvh"
    text = {"empty": "", "truncated": small_bvh(3)[:-30],
            "no channels": small_bvh(2).replace("\tCHANNELS 3 Zrotation Xrotation Yrotation\n", ""),
            "non-number": small_bvh(2).replace("4.0000", "four"), "directory": None}[case]
    if text is None:
        path.mkdir()
    else:
        path.write_text(text, encoding="utf-8")
    out = tmp_path / ("out.vmd" if command == "convert" else "out.npz")
    assert cli.main([command, str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("machinedancing: error: ") and "\n" not in err and str(path) in err
    assert not out.exists() and [p.name for p in tmp_path.iterdir() if p.name != "bad.bvh"] == []


def test_bvh_files_are_told_apart_from_vmds(tmp_path):
    named = tmp_path / "x.bvh"
    named.write_text("")
    other = tmp_path / "capture.txt"
    other.write_text(small_bvh(1))
    vmd = tmp_path / "dance.vmd"
    vmd.write_bytes(b"Vocaloid Motion Data 0002\0\0\0\0\0")
    assert is_bvh_file(named) and is_bvh_file(other) and not is_bvh_file(vmd) and not is_bvh_file(tmp_path / "no")
