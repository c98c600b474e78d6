# SPDX-License-Identifier: GPL-3.0-or-later
"""Motion capture commands: ``convert`` (BVH -> VMD) and the BVH side of ``bake``.

    python -m machinedancing convert IN.bvh -o OUT.vmd [--fps 30] [--map MAP.toml] [--plant-feet]
                                     [--every-frame | --rotation-tolerance DEG --position-tolerance UNITS]

Bad input is one line on stderr and exit code 2 (the dispatcher in :mod:`.dispatch`);
outputs are written through a temporary file and a rename.
"""
from __future__ import annotations

import math

JOINT_MAP_HELP = ("a joint map (TOML: [bones] role = \"joint name\") for joint names the automatic "
                  "matching does not know; see the README's 'Motion capture' section")


def add_commands(subparsers) -> None:
    """Add ``convert`` to the top-level ``subparsers``."""
    convert = subparsers.add_parser(
        "convert", help="convert a BVH motion capture to a VMD for the standard MMD model",
        description="Retarget a BVH motion capture (any rest pose, any joint naming the matcher "
                    "knows: Poser / Second Life, CMU, Mixamo, Rokoko, Blender, MMD; or --map) onto "
                    "the standard MMD skeleton and write it as a VMD: FK keys for センター and the "
                    "19 pose bones at 30 fps, leg IK switched off, frame 0 = the capture's first "
                    "frame.  Limbs keep the capture's world directions and twists; the centre's "
                    "path is scaled by the ratio of leg lengths, with the feet on the floor.")
    convert.add_argument("input", metavar="IN.bvh", help="the motion capture")
    convert.add_argument("-o", "--output", required=True, metavar="OUT.vmd", help="the VMD to write")
    convert.add_argument("--fps", type=float, default=30.0,
                         help="samples per second taken from the capture (default 30: one per VMD frame)")
    convert.add_argument("--map", default=None, metavar="MAP.toml", help=JOINT_MAP_HELP)
    convert.add_argument("--plant-feet", action="store_true",
                         help="plant the feet (captures skate too): a standing foot stays where it landed, "
                              "the lowest sole on the floor, the legs keyed through 足ＩＫ / つま先ＩＫ with "
                              "IK on; the upper body as captured")
    from .model import add_key_arguments
    add_key_arguments(convert, "By default the VMD has sparse bezier keys that play back within the "
                               "tolerances below at every frame.")
    convert.set_defaults(run=run_convert)


def is_bvh_file(path) -> bool:
    """True for a ``.bvh`` name or a file whose text starts with ``HIERARCHY`` (any other suffix).

    Light on purpose (no numpy): ``bake`` asks it before refusing a bad VMD in milliseconds.
    """
    from pathlib import Path

    path = Path(path)
    if path.suffix.lower() == ".bvh":
        return True
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
    except OSError:
        return False
    return head.lstrip(b"\xef\xbb\xbf \t\r\n").upper().startswith(b"HIERARCHY")


def check_fps(fps: float) -> None:
    from ..errors import UserInputError

    if not (math.isfinite(fps) and 1.0 <= fps <= 1000.0):
        raise UserInputError(f"--fps {fps:g} is not a sampling rate; give one between 1 and 1000 "
                             f"samples per second, e.g. --fps 30")


def run_convert(args) -> int:
    from ..fileio import check_output_path
    from ..pipeline import capture_dance, write_dance_vmd

    from .model import key_tolerance

    check_fps(args.fps)
    tolerance = key_tolerance(args.rotation_tolerance, args.position_tolerance)
    check_output_path(args.output, option="-o", example="dance.vmd")
    dance = capture_dance(args.input, fps=args.fps, joint_map=args.map)
    if args.plant_feet:
        from ..pipeline import plant_dance
        dance = plant_dance(dance)
    write_dance_vmd(dance, args.output, every_frame=args.every_frame, tolerance=tolerance,
                    ik_legs=args.plant_feet)
    keys = ("every frame" if args.every_frame else
            f"reduced within {tolerance.rotation_deg:g}° and {tolerance.position:g} units")
    legs = (f", feet planted ({dance.feet.contacts.mean():.0%} of the sole points' frames standing), legs "
            "through 足ＩＫ / つま先ＩＫ, IK on" if args.plant_feet else ", IK off")
    print(f"wrote {args.output}: {dance.pose.shape[0]} poses at {args.fps:g} fps "
          f"({dance.duration:.1f} s), keys for 20 bones ({keys}){legs}")
    return 0


def run_bake_capture(args) -> int:
    """``bake IN.bvh -o OUT.npz``: the capture's 79-d poses and standard joints at ``--fps``."""
    import numpy as np

    from ..motion.bake import BakedMotion, save_baked
    from ..motion.bvh_retarget import load_capture, sample_times
    from ..fileio import check_output_path
    from ..motion.skeleton import STANDARD

    check_fps(args.fps)
    check_output_path(args.output, option="-o", example="dance.npz")
    capture = load_capture(args.input, getattr(args, "map", None))
    times = sample_times(capture, args.fps)
    pose = capture.poses_at(times)
    baked = BakedMotion(pose=pose.astype(np.float32), joints=STANDARD.joints_from_pose(pose),
                        joint_names=STANDARD.names, fps=float(args.fps), frames=times * 30.0)
    save_baked(args.output, baked)
    print(f"wrote {args.output}: {pose.shape[0]} poses at {args.fps:g} fps "
          f"({capture.motion.duration:.1f} s of capture), {len(STANDARD.names)} joints")
    return 0
