# SPDX-License-Identifier: GPL-3.0-or-later
"""VMD reading/writing: byte-identical round trips, decoded content, building, CLI and bad input."""
import json
import os
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from machinedancing.core.motion import vmd, vmd_file
from machinedancing.core.errors import VmdFormatError
from vmd_builders import (LINEAR, UNDECODABLE_NAME, build_vmd, bone_record, count_offsets, every_section_spec,
                          every_section_vmd, mmd_block, name_field)

ADDON = Path(__file__).resolve().parents[3] / "addon"


# ---------------------------------------------------------------------------- round trips

def test_every_shared_vmd_round_trips_byte_identically(shared_mmd):
    files = sorted(shared_mmd.glob("*.vmd"))
    assert len(files) >= 4, files
    for path in files:
        data = path.read_bytes()
        motion = vmd_file.read_vmd(path)
        assert motion.bones.shape[0] > 1000, path.name
        assert vmd_file.serialize_vmd(motion) == data, path.name


def test_shared_vmd_copied_through_tracks_keeps_every_key(shared_mmd, tmp_path):
    """bone_tracks -> from_bone_tracks -> write -> read gives back the same keys and curves."""
    motion = vmd_file.read_vmd(shared_mmd / "wavefile_v2.vmd")
    tracks = motion.bone_tracks()
    out = tmp_path / "rebuilt.vmd"
    vmd_file.write_vmd(vmd.VmdMotion.from_bone_tracks(tracks, model_name=motion.model_name), out)
    again = vmd_file.read_vmd(out).bone_tracks()
    assert list(again) == list(tracks)
    for name, t in tracks.items():
        np.testing.assert_array_equal(again[name].frames, t.frames)
        np.testing.assert_array_equal(again[name].locations, t.locations)
        np.testing.assert_array_equal(again[name].rotations, t.rotations)
        np.testing.assert_array_equal(again[name].interpolation, t.interpolation)


@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("seed", [0, 1])
def test_built_vmd_with_every_section_round_trips(version, seed):
    data = every_section_vmd(seed, version=version)
    motion = vmd_file.parse_vmd(data)
    assert motion.version == version
    assert all(n > 0 for n in motion.counts().values())
    assert vmd_file.serialize_vmd(motion) == data


@pytest.mark.parametrize("sections", [1, 2, 3, 4, 5, 6])
def test_file_ending_after_any_section_is_valid_and_written_back_the_same(sections):
    spec = every_section_spec(3)
    for kind in ("bones", "morphs", "cameras", "lights", "shadows", "properties")[sections:]:
        spec[kind] = []
    data = build_vmd(**spec, sections=sections)
    motion = vmd_file.parse_vmd(data)
    assert motion.section_count == sections
    assert vmd_file.serialize_vmd(motion) == data


def test_trailing_bytes_and_signature_padding_are_kept():
    data = every_section_vmd(2, trailing=b"\x01\x02 extra tool data")
    motion = vmd_file.parse_vmd(data)
    assert motion.trailing == b"\x01\x02 extra tool data"
    assert vmd_file.serialize_vmd(motion) == data
    odd = build_vmd(bones=[dict(name="センター", frame=0)], signature_padding=b"\xaa")
    assert vmd_file.serialize_vmd(vmd_file.parse_vmd(odd)) == odd


def test_empty_sections_round_trip():
    data = build_vmd()
    motion = vmd_file.parse_vmd(data)
    assert motion.counts() == {s: 0 for s in vmd.SECTIONS}
    assert motion.bone_tracks() == {} and motion.frame_range() is None
    assert vmd_file.serialize_vmd(motion) == data


def test_adding_keys_to_an_early_ending_file_writes_the_sections_up_to_them():
    motion = vmd_file.parse_vmd(build_vmd(bones=[dict(name="センター", frame=0)], sections=1))
    motion.lights = np.zeros(2, dtype=vmd.LIGHT_DTYPE)
    again = vmd_file.parse_vmd(vmd_file.serialize_vmd(motion))
    assert again.section_count == 4 and again.lights.shape[0] == 2 and again.bones.shape[0] == 1


# ---------------------------------------------------------------------------- decoded content

def test_header_fields_decode():
    m2 = vmd_file.parse_vmd(every_section_vmd(0, version=2))
    m1 = vmd_file.parse_vmd(every_section_vmd(0, version=1))
    assert (m2.version, m2.model_name, len(m2.model_name_raw)) == (2, "初音ミクVer2", 20)
    assert (m1.version, m1.model_name, len(m1.model_name_raw)) == (1, "ミク", 10)


def test_bone_tracks_group_sort_and_take_the_later_duplicate():
    spec = every_section_spec(0)
    tracks = vmd_file.parse_vmd(build_vmd(**spec)).bone_tracks()
    # first-appearance order; 0xFD- and NUL-padded センター are one bone
    assert list(tracks)[:4] == ["センター", "左足ＩＫ", "右ひじ", "上半身2"]
    centre = [r for r in spec["bones"] if r["name"] == "センター"]
    assert len(tracks["センター"]) == len(centre)
    for t in tracks.values():
        assert np.all(np.diff(t.frames) > 0), t.name
        assert t.frames.dtype == np.int64 and t.locations.shape == (len(t), 3)
        assert t.rotations.shape == (len(t), 4) and t.interpolation.shape == (len(t), 4, 4)
        assert t.interpolation.dtype == np.uint8
    neck = tracks["首"]
    np.testing.assert_array_equal(neck.frames, [2, 10])
    np.testing.assert_array_equal(neck.locations[1], [4.0, 5.0, 6.0])     # the later key on frame 10
    # values and curves of each named bone, from the spec (curves ignore MMD 9's physics bytes)
    for name in ("左足ＩＫ", "右ひじ"):
        recs = sorted((r for r in spec["bones"] if r["name"] == name), key=lambda r: r["frame"])
        t = tracks[name]
        np.testing.assert_array_equal(t.frames, [r["frame"] for r in recs])
        np.testing.assert_array_equal(t.locations, np.float32([r["loc"] for r in recs]))
        np.testing.assert_array_equal(t.rotations, np.float32([r["rot"] for r in recs]))
        np.testing.assert_array_equal(t.interpolation, [r["curves"] for r in recs])


def test_names_cut_inside_a_multibyte_character_or_padded_decode():
    assert vmd.decode_name("左人指３先端ＩＫ".encode("cp932")[:15]) == "左人指３先端Ｉ"
    assert vmd.decode_name(name_field("センター", 15, b"\xfd")) == "センター"
    assert vmd.decode_name(name_field("センター", 15, b"\0")) == "センター"
    assert vmd.decode_name("右足ＩＫ".encode("cp932") + b"\xfd\xfd") == "右足ＩＫ"    # 0xFD without a NUL
    assert vmd.decode_name(b"abc\0garbage") == "abc"
    assert "\ufffd" in vmd.decode_name(UNDECODABLE_NAME)


def test_undecodable_name_round_trips_from_its_raw_bytes():
    data = build_vmd(bones=[dict(name=UNDECODABLE_NAME, frame=f) for f in (0, 5)])
    tracks = vmd_file.parse_vmd(data).bone_tracks()
    (track,) = tracks.values()
    with pytest.raises(UnicodeEncodeError):
        track.name.encode("cp932")
    rebuilt = vmd_file.parse_vmd(vmd_file.serialize_vmd(vmd.VmdMotion.from_bone_tracks(tracks)))
    assert rebuilt.bones["name"].tolist() == [name_field(UNDECODABLE_NAME, 15).rstrip(b"\0")] * 2
    assert list(rebuilt.bone_tracks()) == [track.name]


def test_morph_camera_light_shadow_and_property_sections_decode():
    spec = every_section_spec(1)
    motion = vmd_file.parse_vmd(build_vmd(**spec))
    morphs = motion.morph_tracks()
    assert list(morphs) == ["まばたき", "あ", "にやり２", "ウィンク右ウィ"]
    blink = sorted((r for r in spec["morphs"] if r["name"] == "まばたき"), key=lambda r: r["frame"])
    np.testing.assert_array_equal(morphs["まばたき"].frames, [r["frame"] for r in blink])
    np.testing.assert_array_equal(morphs["まばたき"].weights, np.float32([r["weight"] for r in blink]))
    assert motion.morph_names()[:1] == [spec["morphs"][0]["name"]]
    cam = motion.cameras
    np.testing.assert_array_equal(cam["frame"], [r["frame"] for r in spec["cameras"]])
    np.testing.assert_array_equal(cam["distance"], np.float32([r["distance"] for r in spec["cameras"]]))
    np.testing.assert_array_equal(cam["position"], np.float32([r["position"] for r in spec["cameras"]]))
    np.testing.assert_array_equal(cam["rotation"], np.float32([r["rotation"] for r in spec["cameras"]]))
    assert [bytes(b) for b in cam["interpolation"]] == [r["interp"] for r in spec["cameras"]]
    np.testing.assert_array_equal(cam["fov"], [r["fov"] for r in spec["cameras"]])
    np.testing.assert_array_equal(cam["perspective"], [r["perspective"] for r in spec["cameras"]])
    np.testing.assert_array_equal(motion.lights["direction"], np.float32([r["direction"] for r in spec["lights"]]))
    np.testing.assert_array_equal(motion.lights["color"], np.float32([r["color"] for r in spec["lights"]]))
    np.testing.assert_array_equal(motion.shadows["mode"], [r["mode"] for r in spec["shadows"]])
    np.testing.assert_array_equal(motion.shadows["distance"], np.float32([r["distance"] for r in spec["shadows"]]))
    props = motion.properties
    assert [p.frame for p in props] == [0, 30, 60, 90]
    assert [p.shown for p in props] == [True, True, False, True]
    assert props[1].ik_states == [("左足ＩＫ", False), ("右足ＩＫ", True)]
    assert props[3].ik_states_raw == [2, 1]
    assert motion.ik_names()[:3] == ["左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ"]


def test_ik_enabled_is_a_step_function_over_property_frames():
    motion = vmd_file.parse_vmd(every_section_vmd(0))
    frames = np.array([0, 29.9, 30, 45.5, 89, 90, 1000])
    np.testing.assert_array_equal(motion.ik_enabled("左足ＩＫ", frames), [1, 1, 0, 0, 0, 1, 1])
    np.testing.assert_array_equal(motion.ik_enabled("右足ＩＫ", frames), [1] * 7)
    np.testing.assert_array_equal(motion.ik_enabled("左つま先ＩＫ", frames), [1] * 7)   # held after frame 0
    np.testing.assert_array_equal(motion.ik_enabled("never mentioned", frames), [1] * 7)
    late = vmd_file.parse_vmd(build_vmd(properties=[
        dict(frame=50, show=1, ik=[("左足ＩＫ", 0)]), dict(frame=80, show=1, ik=[("左足ＩＫ", 1)]),
        dict(frame=80, show=1, ik=[("左足ＩＫ", 0)])]))          # same frame twice: the later wins
    np.testing.assert_array_equal(late.ik_enabled("左足ＩＫ", [0, 50, 79, 80, 200]), [0, 0, 0, 0, 0])


def test_counts_frame_range_and_key_counts():
    spec = every_section_spec(0)
    motion = vmd_file.parse_vmd(build_vmd(**spec))
    assert motion.counts()["bone keys"] == len(spec["bones"])
    assert motion.bone_key_counts()["首"] == 3                   # records, duplicates included
    assert motion.bone_key_counts()["センター"] == len([r for r in spec["bones"] if r["name"] == "センター"])
    assert sum(motion.morph_key_counts().values()) == len(spec["morphs"])
    assert motion.frame_range() == (0, 1000)


# ---------------------------------------------------------------------------- building

def test_blocks_from_curves_match_mmds_layout_and_read_back():
    rng = np.random.default_rng(5)
    curves = rng.integers(0, 128, size=(50, 4, 4)).astype(np.uint8)
    blocks = vmd.blocks_from_curves(curves)
    for k in range(50):
        c = [tuple(int(v) for v in row) for row in curves[k]]
        expected = bytearray(mmd_block(c))
        if expected[2:4] == bytes((99, 15)):
            expected[2:4] = b"\0\0"
        assert blocks[k].tobytes() == bytes(expected)
    np.testing.assert_array_equal(vmd.curves_from_blocks(blocks), curves)
    with pytest.raises(ValueError):
        vmd.blocks_from_curves(np.full((1, 4, 4), 128))


def test_from_bone_tracks_writes_a_valid_vmd_with_a_property_frame():
    rng = np.random.default_rng(0)
    curves = rng.integers(0, 128, size=(3, 4, 4)).astype(np.uint8)
    t1 = vmd.BoneTrack("センター", np.array([0, 10, 25]), rng.normal(size=(3, 3)),
                       np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)), curves)
    t2 = vmd.BoneTrack.linear("左足", [0, 7], rotations=[[0, 0, 0, 1], [0.6, 0, 0, 0.8]])
    morph = vmd.MorphTrack("あ", np.array([0, 3]), np.array([0.0, 1.0]))
    motion = vmd.VmdMotion.from_bone_tracks([t1, t2], model_name="初音ミク",
                                            ik_enabled={"左足ＩＫ": False, "右足ＩＫ": True}, morph_tracks=[morph])
    data = vmd_file.serialize_vmd(motion)
    assert data[:30] == b"Vocaloid Motion Data 0002" + b"\0" * 5
    assert data[30:50] == name_field("初音ミク", 20)
    assert data[50:54] == struct.pack("<I", 5)
    c = [tuple(int(v) for v in row) for row in curves[1]]
    assert data[54 + 111:54 + 222] == bone_record(
        "センター", 10, tuple(np.float32(t1.locations[1])), (0.0, 0.0, 0.0, 1.0), mmd_block(c))
    back = vmd_file.parse_vmd(data)
    assert back.section_count == 6
    tracks = back.bone_tracks()
    assert list(tracks) == ["センター", "左足"]
    np.testing.assert_allclose(tracks["センター"].locations, t1.locations, atol=1e-6)
    np.testing.assert_array_equal(tracks["センター"].interpolation, curves)
    np.testing.assert_array_equal(tracks["左足"].interpolation, np.full((2, 4, 4), LINEAR))
    np.testing.assert_array_equal(back.morph_tracks()["あ"].weights, [0.0, 1.0])
    (prop,) = back.properties
    assert (prop.frame, prop.shown, prop.ik_states) == (0, True, [("左足ＩＫ", False), ("右足ＩＫ", True)])
    assert not back.ik_enabled("左足ＩＫ", [0, 100]).any() and back.ik_enabled("右足ＩＫ", [0, 100]).all()


def test_from_bone_tracks_cuts_long_names_and_rejects_unencodable_ones():
    long = vmd.BoneTrack.linear("とても長いボーンの名前です", [0])
    data = vmd_file.serialize_vmd(vmd.VmdMotion.from_bone_tracks({"x": long}))
    assert data[54:69] == "とても長いボーンの名前です".encode("cp932")[:15]
    with pytest.raises(VmdFormatError, match="cp932"):
        vmd.VmdMotion.from_bone_tracks([vmd.BoneTrack.linear("bone😀", [0])])
    with pytest.raises(ValueError):
        vmd.VmdMotion.from_bone_tracks([vmd.BoneTrack.linear("首", [-1])])


def test_write_vmd_is_atomic_and_leaves_nothing_on_failure(tmp_path):
    out = tmp_path / "m.vmd"
    motion = vmd_file.parse_vmd(every_section_vmd(0))
    vmd_file.write_vmd(motion, out)
    assert out.read_bytes() == every_section_vmd(0)
    motion.properties[0].ik_names_raw[0] = b"short"          # invalid: serialising fails
    with pytest.raises(ValueError):
        vmd_file.write_vmd(motion, tmp_path / "bad.vmd")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.vmd"]


# ---------------------------------------------------------------------------- bad input (in process)

def _bad_inputs():
    good = every_section_vmd(0)
    offsets = count_offsets(every_section_spec(0))
    huge_bones = bytearray(good)
    huge_bones[offsets["bones"]:offsets["bones"] + 4] = struct.pack("<I", 0xFFFFFFFF)
    huge_cams = bytearray(good)
    huge_cams[offsets["cameras"]:offsets["cameras"] + 4] = struct.pack("<I", 1000)
    return {
        "truncated": (good[:offsets["morphs"] - 50], "bone keys", offsets["bones"]),
        "truncated inside a count": (good[:offsets["lights"] + 2], "light keys", offsets["lights"]),
        "wrong header": (b"Vocaloid Motion Data 0003" + good[25:], "header", 0),
        "count too large": (bytes(huge_bones), "bone keys", offsets["bones"]),
        "camera count too large": (bytes(huge_cams), "camera keys", offsets["cameras"]),
        "not a VMD": (b"\x89PNG\r\n\x1a\n" + bytes(200), "header", 0),
        "empty": (b"", "header", 0),
        "header only": (good[:50], "bone keys", 50),
        "short header": (good[:40], "header", 40),
    }


@pytest.mark.parametrize("case", list(_bad_inputs()))
def test_bad_input_raises_vmd_format_error_naming_section_and_offset(case):
    data, section, offset = _bad_inputs()[case]
    with pytest.raises(VmdFormatError) as info:
        vmd_file.parse_vmd(data, path="some/file.vmd")
    err = info.value
    assert (err.section, err.offset) == (section, offset)
    text = str(err)
    assert "\n" not in text and text.startswith("some/file.vmd") and f"byte {offset}" in text


def _peak_bytes_refusing(data: bytes) -> int:
    """Peak traced allocation while ``parse_vmd`` refuses ``data`` (it must raise VmdFormatError)."""
    tracemalloc.start()
    try:
        with pytest.raises(VmdFormatError):
            vmd_file.parse_vmd(data)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak


def test_a_huge_claimed_count_allocates_nothing_proportional():
    data = build_vmd(bones=[dict(name="センター", frame=0)])
    assert _peak_bytes_refusing(data[:50] + struct.pack("<I", 0xFFFFFFFF) + data[54:]) < 1_000_000
    props = build_vmd(properties=[dict(frame=0, show=1, ik=[("左足ＩＫ", 1)])])
    assert _peak_bytes_refusing(props[:-30] + struct.pack("<IBI", 0, 1, 0xFFFFFFFF) + props[-21:]) < 1_000_000


def test_unknown_bone_names_are_kept(tmp_path):
    data = build_vmd(bones=[dict(name="謎のボーン", frame=0), dict(name="センター", frame=0)])
    motion = vmd_file.parse_vmd(data)
    assert list(motion.bone_tracks()) == ["謎のボーン", "センター"]
    assert vmd_file.serialize_vmd(motion) == data


# ---------------------------------------------------------------------------- CLI

def _cli(*args):
    env = dict(os.environ, PYTHONPATH=str(ADDON))
    return subprocess.run([sys.executable, "-m", "machinedancing", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=120)


def test_cli_info_reports_sections_frames_and_names(tmp_path):
    path = tmp_path / "every.vmd"
    path.write_bytes(every_section_vmd(0))
    proc = _cli("vmd", "info", path, "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["version"] == 2 and info["model_name"] == "初音ミクVer2"
    assert info["counts"] == {"bone keys": len(every_section_spec(0)["bones"]), "morph keys": 19, "camera keys": 6, "light keys": 6,
                              "self-shadow keys": 6, "property frames": 4}
    assert info["frame_range"] == [0, 1000]
    assert info["bones"]["首"] == 3 and info["morphs"]["ウィンク右ウィ"] == 1
    assert info["ik"]["左足ＩＫ"] == [[0, True], [30, False], [90, True]]
    text = _cli("vmd", "info", path)
    assert text.returncode == 0, text.stderr
    assert "bone keys" in text.stdout and "首" in text.stdout and "0..1000" in text.stdout
    early = tmp_path / "early.vmd"
    early.write_bytes(build_vmd(bones=[dict(name="センター", frame=3)], sections=1))
    early_info = json.loads(_cli("vmd", "info", early, "--json").stdout)
    assert early_info["sections_present"] == ["bone keys"] and early_info["frame_range"] == [3, 3]


def test_cli_copy_is_byte_identical(tmp_path):
    src, dst = tmp_path / "in.vmd", tmp_path / "sub" / "out.vmd"
    src.write_bytes(every_section_vmd(1, version=1))
    proc = _cli("vmd", "copy", src, dst)
    assert proc.returncode == 0, proc.stderr
    assert dst.read_bytes() == src.read_bytes()


def test_cli_help_for_each_command():
    for args in (("vmd", "--help"), ("vmd", "info", "--help"), ("vmd", "copy", "--help")):
        proc = _cli(*args)
        assert proc.returncode == 0 and "usage:" in proc.stdout, args


def _check_one_line_error(proc, name, section, offset=None):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert name in lines[0] and f"section {section}" in lines[0] and "byte " in lines[0], lines[0]
    if offset is not None:
        assert f"byte {offset}," in lines[0] or f"byte {offset}:" in lines[0], lines[0]


@pytest.mark.parametrize("case", list(_bad_inputs()))
def test_cli_bad_input_is_one_line_exit_2(case, tmp_path):
    data, section, offset = _bad_inputs()[case]
    path = tmp_path / f"{case.replace(' ', '_')}.vmd"
    path.write_bytes(data)
    _check_one_line_error(_cli("vmd", "info", path), path.name, section, offset)


def test_cli_copy_of_bad_input_writes_nothing(tmp_path):
    data, section, offset = _bad_inputs()["truncated"]
    src, dst = tmp_path / "cut.vmd", tmp_path / "out.vmd"
    src.write_bytes(data)
    _check_one_line_error(_cli("vmd", "copy", src, dst), "cut.vmd", section, offset)
    assert not dst.exists()


def test_cli_directory_and_missing_file(tmp_path):
    _check_one_line_error(_cli("vmd", "info", tmp_path), str(tmp_path), "file", 0)
    _check_one_line_error(_cli("vmd", "info", tmp_path / "nope.vmd"), "nope.vmd", "file", 0)
    _check_one_line_error(_cli("vmd", "copy", tmp_path / "nope.vmd", tmp_path / "o.vmd"), "nope.vmd", "file", 0)
