# SPDX-License-Identifier: GPL-3.0-or-later
"""Motion commands: ``vmd info``, ``vmd copy`` and ``bake`` (of a VMD; a BVH goes to :mod:`.mocap`).

Every command reports bad input as one line on stderr (through the dispatcher in
:mod:`.dispatch`) and exits with code 2.
"""
from __future__ import annotations

import json
import sys


def add_commands(subparsers) -> None:
    """Add this module's commands to the top-level ``subparsers``."""
    _add_vmd_commands(subparsers)
    _add_bake_command(subparsers)


# ---------------------------------------------------------------------------- vmd info / vmd copy

def _add_vmd_commands(subparsers) -> None:
    vmd_parser = subparsers.add_parser(
        "vmd", help="inspect or copy VMD motion files",
        description="Inspect or copy MikuMikuDance VMD motion files.")
    vmd_sub = vmd_parser.add_subparsers(dest="vmd_command", required=True, metavar="SUBCOMMAND")

    info = vmd_sub.add_parser(
        "info", help="counts per section, frame range, bone and morph names with key counts",
        description="Print what a VMD holds: the header (version, model name), the number of "
                    "records in each section (bone keys, morph keys, camera, light, self-shadow, "
                    "IK/show property frames), the frame range, every bone and morph name with "
                    "its key count, and the IK bones the property frames switch.")
    info.add_argument("file", metavar="FILE", help="the .vmd file")
    info.add_argument("--json", action="store_true",
                      help="print one JSON object instead of text (keys: path, version, model_name, "
                           "sections_present, counts, frame_range, bones, morphs, ik)")
    info.set_defaults(run=run_vmd_info)

    copy = vmd_sub.add_parser(
        "copy", help="read a VMD and write it again (byte-identical for a well-formed file)",
        description="Read IN and write it to OUT through MachineDancing's VMD reader and writer. "
                    "A well-formed VMD comes out byte-identical; a malformed one is reported "
                    "(file, section, byte offset) and OUT is not written.")
    copy.add_argument("input", metavar="IN", help="the .vmd file to read")
    copy.add_argument("output", metavar="OUT", help="where to write the copy (written atomically)")
    copy.set_defaults(run=run_vmd_copy)


def read_checked_vmd(path):
    """Read a VMD for a command, checking its structure before numpy is imported.

    A bad file (truncated, wrong header, impossible counts) is refused in
    milliseconds with the same VmdFormatError :func:`..motion.vmd_file.read_vmd` would raise.
    """
    from ..motion.vmd_layout import read_vmd_bytes, scan_vmd

    data = read_vmd_bytes(path)
    layout = scan_vmd(data, path)
    from pathlib import Path

    from ..motion.vmd_file import parse_vmd

    motion = parse_vmd(data, path, layout=layout)
    motion.path = Path(path)
    return motion


def vmd_summary(motion) -> dict:
    """The facts ``vmd info`` prints, as a JSON-ready dict."""
    from ..motion.vmd_layout import SECTIONS

    counts = motion.counts()
    frame_range = motion.frame_range()
    ik = {}
    for pf in motion.properties:
        for name, on in pf.ik_states:
            ik.setdefault(name, []).append([pf.frame, bool(on)])
    return {
        "path": str(motion.path) if motion.path is not None else None,
        "version": motion.version,
        "model_name": motion.model_name,
        "sections_present": list(SECTIONS[:motion.section_count]),
        "counts": counts,
        "frame_range": list(frame_range) if frame_range is not None else None,
        "bones": motion.bone_key_counts(),
        "morphs": motion.morph_key_counts(),
        "ik": ik,
        "trailing_bytes": len(motion.trailing),
    }


def run_vmd_info(args) -> int:
    summary = vmd_summary(read_checked_vmd(args.file))
    if args.json:
        json.dump(summary, sys.stdout, ensure_ascii=False, indent=2)
        sys.stdout.write("\n")
        return 0
    out = [f"{args.file}: VMD v{summary['version']}, model {summary['model_name']!r}"]
    absent = [s for s in summary["counts"] if s not in summary["sections_present"]]
    for section, count in summary["counts"].items():
        note = "  (absent: the file ends before it)" if section in absent else ""
        out.append(f"  {section:<17} {count:>7}{note}")
    fr = summary["frame_range"]
    if fr is None:
        out.append("  frames            none")
    else:
        out.append(f"  frames            {fr[0]}..{fr[1]} ({(fr[1] - fr[0]) / 30.0:.1f} s at 30 fps)")
    if summary["trailing_bytes"]:
        out.append(f"  trailing bytes    {summary['trailing_bytes']} (kept)")
    for title, names in (("bones", summary["bones"]), ("morphs", summary["morphs"])):
        out.append(f"{title} ({len(names)}), keys per name:")
        out.extend(f"  {count:>6}  {name}" for name, count in names.items())
    if summary["ik"]:
        out.append("IK states (frame: on/off):")
        for name, states in summary["ik"].items():
            text = ", ".join(f"{f}: {'on' if on else 'off'}" for f, on in states)
            out.append(f"  {name}  {text}")
    print("\n".join(out))
    return 0


def run_vmd_copy(args) -> int:
    motion = read_checked_vmd(args.input)
    from ..motion.vmd_file import write_vmd

    write_vmd(motion, args.output)
    counts = motion.counts()
    print(f"wrote {args.output}: {counts['bone keys']} bone keys, {counts['morph keys']} morph keys, "
          f"{sum(counts.values()) - counts['bone keys'] - counts['morph keys']} other records")
    return 0


# ---------------------------------------------------------------------------- bake

BAKE_NPZ_LAYOUT = """\
OUT.npz holds (numpy .npz, no pickled objects; load with numpy.load):
  pose         (T, 79) float32  per frame: the centre position (3, MMD units: where
                                the standard skeleton's センター must be; with an
                                unrotated centre, the centre's world translation from
                                its rest head), then 19 quaternions x, y, z, w, each
                                the bone's rotation relative to its parent, in this
                                order: 上半身 上半身2 首 頭 下半身 左肩 左腕 左ひじ 左手首
                                右肩 右腕 右ひじ 右手首 左足 左ひざ 左足首 右足 右ひざ 右足首
                                (signs continuous over time, w >= 0 on frame 0)
  joints       (T, 26, 3) float32  world positions of the 26 standard bones after IK,
                                MMD units (left-handed, +Y up, the model faces -Z;
                                1 unit is about 8 cm)
  joint_names  (26,) str        the Japanese bone names of the joints, in order
  fps          () float64       samples per second (--fps)
  frames       (T,) float64     the VMD frame sampled by each row (30 per second):
                                0, 30/fps, 60/fps, ... up to the last bone key
The legs come from MMD's IK (足ＩＫ, つま先ＩＫ; property frames that switch IK off
are followed); 全ての親, グルーブ, 腰 and the twist bones are folded into the pose
bones; bones the standard skeleton does not know are ignored."""


def _add_bake_command(subparsers) -> None:
    import argparse

    bake = subparsers.add_parser(
        "bake", help="bake a VMD dance (or a BVH capture) into the paper's 79-d poses and joint positions (.npz)",
        description="Sample the motion of IN.vmd at --fps on the standard MMD skeleton, solve the "
                    "leg IK as MMD does, and write the 79-d pose sequence (centre position + 19 "
                    "quaternions) with the joint positions to OUT.npz.  A BVH motion capture "
                    "(IN.bvh) is retargeted onto the standard skeleton as `convert` does (frames "
                    "count from its first frame; --map for its joint names).",
        epilog=BAKE_NPZ_LAYOUT, formatter_class=argparse.RawDescriptionHelpFormatter)
    bake.add_argument("input", metavar="IN.vmd", help="the VMD motion (or .bvh capture) to bake")
    bake.add_argument("-o", "--output", metavar="OUT.npz", required=True,
                      help="where to write the arrays (written atomically)")
    bake.add_argument("--fps", type=float, default=30.0,
                      help="samples per second (default 30, MMD's own rate; any rate up to 1000, "
                           "fractional frames are interpolated with the VMD's curves)")
    from .mocap import JOINT_MAP_HELP

    bake.add_argument("--map", default=None, metavar="MAP.toml", help="BVH only: " + JOINT_MAP_HELP)
    bake.set_defaults(run=run_bake)


def run_bake(args) -> int:
    import math

    from .mocap import is_bvh_file
    from ..errors import UserInputError
    from ..fileio import check_output_path

    if is_bvh_file(args.input):
        from .mocap import run_bake_capture

        return run_bake_capture(args)
    if args.map is not None:
        raise UserInputError(f"--map is for BVH captures; {args.input} is baked as a VMD (drop --map)")

    if not (math.isfinite(args.fps) and 0.0 < args.fps <= 1000.0):
        raise UserInputError(f"--fps {args.fps:g} is not a sampling rate; give one between 0 and "
                             f"1000 frames per second, e.g. --fps 30")
    check_output_path(args.output, option="-o", example="dance.npz")
    motion = read_checked_vmd(args.input)
    from ..motion.bake import bake_motion, save_baked

    baked = bake_motion(motion, fps=args.fps)
    save_baked(args.output, baked)
    frames = baked.frames
    print(f"wrote {args.output}: {frames.shape[0]} poses at {args.fps:g} fps "
          f"(VMD frames {frames[0]:g}..{frames[-1]:g}), {len(baked.joint_names)} joints")
    return 0
