# SPDX-License-Identifier: GPL-3.0-or-later
"""Fuzzing the BVH reader and converter: every mutated file either reads (and then poses, maps and
converts to finite poses, or refuses its joints with a UserInputError) or raises BvhFormatError in
one line naming the file; nothing else escapes, nothing hangs."""
import re
import time

import numpy as np
import pytest

from bvh_builders import build_skeleton, capture_bvh, smooth_pose, small_bvh
from machinedancing.core.motion.bvh import parse_bvh
from machinedancing.core.motion.bvh_retarget import CaptureRetarget, map_capture_joints
from machinedancing.core.errors import BvhFormatError, UserInputError

HANG_GUARD_S = 2.0          # per case; generous (a case takes a few milliseconds)
_GARBAGE = ["", "{", "}", "nan", "inf", "-", "1e999", "1e12", "0", "-0.0", "JOINT", "End", "Site", "OFFSET",
            "CHANNELS", "MOTION", "Frames:", "7", "Xrotation", "Qrotation", "é", "\x00", "3.5.1", "9" * 30]


#: Frame times that broke through before (overflow, a huge stride, an index of -2**63) and their neighbours.
_FRAME_TIMES = ["1e-320", "5e-324", "1e-300", "1e308", "1e300", "1e-5", "11", "-0.01", "0", "inf", "nan", "0x10"]
#: Digits str.isdigit() takes that int() refuses, and other non-ASCII counts.
_ODD_DIGITS = ["²", "³", "¹²", "٣", "３", "𝟑", "1²"]

_NUMBERS = ["0", "-0.0", "1e-300", "1e8", "-1e8", "360", "-720", "1e9", "0.5", "1"]


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


class Mutator:
    def __init__(self, text: str, seed: int):
        self.text = text
        self.lines = text.splitlines()
        self.rng = np.random.default_rng(seed)

    def _line(self) -> int:
        return int(self.rng.integers(0, len(self.lines)))

    def truncate(self) -> bytes:
        data = self.text.encode()
        return data[:int(self.rng.integers(0, len(data) + 1))]

    def flip_bytes(self) -> bytes:
        b = bytearray(self.text.encode())
        for _ in range(int(self.rng.integers(1, 6))):
            i = int(self.rng.integers(0, len(b)))
            b[i] ^= int(self.rng.integers(1, 256))
        return bytes(b)

    def replace_token(self) -> bytes:
        lines = list(self.lines)
        i = self._line()
        tokens = lines[i].split() or [""]
        tokens[int(self.rng.integers(0, len(tokens)))] = str(self.rng.choice(_GARBAGE))
        lines[i] = " ".join(tokens)
        return "\n".join(lines).encode()

    def renumber(self) -> bytes:
        """A number replaced by another (still a well-formed file, odd geometry or motion)."""
        lines = list(self.lines)
        for _ in range(int(self.rng.integers(1, 4))):
            numeric = [(i, k) for i in self.rng.integers(0, len(lines), 20)
                       for k, t in enumerate(lines[i].split()) if _is_number(t)]
            if not numeric:
                continue
            i, k = numeric[int(self.rng.integers(0, len(numeric)))]
            tokens = lines[i].split()
            tokens[k] = str(self.rng.choice(_NUMBERS + [f"{self.rng.normal() * 100:.4f}"]))
            lines[i] = " ".join(tokens)
        return "\n".join(lines).encode()

    def delete_or_repeat_line(self) -> bytes:
        lines = list(self.lines)
        i = self._line()
        if self.rng.random() < 0.5:
            del lines[i]
        else:
            lines.insert(i, lines[i])
        return "\n".join(lines).encode()

    def rewrite_count(self) -> bytes:
        lines = list(self.lines)
        counted = [i for i, ln in enumerate(lines) if ln.strip().startswith(("Frames:", "CHANNELS"))]
        i = int(self.rng.choice(counted))
        head = lines[i].split()
        value = int(self.rng.choice([0, 1, 2, 5, 6, 7, 10 ** 9, 2 ** 63]))
        if head[0] == "Frames:":
            lines[i] = f"Frames: {value}"
        else:
            lines[i] = " ".join(["CHANNELS", str(value % 8)] + head[2:])
        return "\n".join(lines).encode()

    def frame_time(self) -> bytes:
        value = str(self.rng.choice(_FRAME_TIMES))
        return re.sub(r"Frame Time:.*", "Frame Time: " + value, self.text).encode()

    def odd_digits(self) -> bytes:
        lines = list(self.lines)
        counted = [i for i, ln in enumerate(lines) if ln.strip().startswith(("Frames:", "CHANNELS"))]
        i = int(self.rng.choice(counted))
        head = lines[i].split()
        head[1] = str(self.rng.choice(_ODD_DIGITS))
        lines[i] = " ".join(head)
        return "\n".join(lines).encode()

    def duplicate_names(self) -> bytes:
        """Every joint given one name (the name-making loop was cubic in the duplicates)."""
        return re.sub(r"^(\s*(?:ROOT|JOINT))\s+\S+", r"\1 joint", self.text, flags=re.M).encode()

    def oversize_hierarchy(self) -> bytes:
        """Thousands of nested joints inserted after the root's CHANNELS line."""
        lines = list(self.lines)
        i = next(k for k, ln in enumerate(lines) if ln.strip().startswith("CHANNELS"))
        n = int(self.rng.choice([500, 2500, 20000]))
        lines[i + 1:i + 1] = ["JOINT a {", "OFFSET 0 1 0", "CHANNELS 0"] * n + ["}"] * n
        return "\n".join(lines).encode()

    def cases(self, n: int):
        ops = [self.truncate, self.flip_bytes, self.renumber, self.replace_token, self.renumber,
               self.delete_or_repeat_line, self.rewrite_count, self.frame_time, self.odd_digits,
               self.duplicate_names, self.oversize_hierarchy]
        for k in range(n):
            yield ops[k % len(ops)]()


def _check_case(data: bytes) -> str:
    t0 = time.perf_counter()
    try:
        motion = parse_bvh(data, "fuzz.bvh")
    except BvhFormatError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith("fuzz.bvh")
        outcome = "error"
    else:
        assert motion.values.shape == (motion.num_frames, sum(len(c) for c in motion.channels))
        times = np.array([0.0, 0.5 * motion.duration, motion.duration + 1.0])
        with np.errstate(all="ignore"):
            rot, pos = motion.sample(times)
            motion.forward_kinematics(rot, pos)
            try:
                capture = CaptureRetarget(motion, map_capture_joints(motion))
            except UserInputError as exc:
                assert "\n" not in str(exc)
                outcome = "refused"
            else:
                assert np.isfinite(capture.poses_at(times)).all()
                outcome = "converted"
    assert time.perf_counter() - t0 < HANG_GUARD_S
    return outcome


@pytest.mark.parametrize("seed", [21, 22])
def test_mutated_captures_read_and_convert_or_raise_the_clean_error(seed):
    text, _ = capture_bvh(build_skeleton("poser", "T" if seed % 2 else "A", seed=seed), smooth_pose(12, seed=seed),
                          frame_time=1 / 120)
    outcomes = {"error": 0, "refused": 0, "converted": 0}
    n_cases = 500
    for data in Mutator(text, seed).cases(n_cases):
        outcomes[_check_case(data)] += 1
    assert sum(outcomes.values()) == n_cases
    # the mutations reach the error path and the conversion path often
    assert outcomes["error"] > n_cases // 10 and outcomes["converted"] > n_cases // 10, outcomes


def test_mutated_small_files_read_or_raise_the_clean_error():
    outcomes = {"error": 0, "refused": 0, "converted": 0}
    for data in Mutator(small_bvh(4), 5).cases(500):
        outcomes[_check_case(data)] += 1
    assert outcomes["error"] > 50 and outcomes["refused"] > 50, outcomes   # two joints: no humanoid


def test_mutated_shared_take_reads_or_raises_the_clean_error(shared_data):
    text = (shared_data / "mocap" / "cmu_salsa" / "60_03_scaled.bvh").read_text()
    lines = text.splitlines()
    head = "\n".join(lines[:400]) + "\n"        # the hierarchy and the first frames
    start = next(i for i, ln in enumerate(lines) if ln.startswith("Frames:"))
    short = head.replace(lines[start], "Frames: " + str(400 - start - 2))
    outcomes = {"error": 0, "refused": 0, "converted": 0}
    for data in Mutator(short, 9).cases(150):
        outcomes[_check_case(data)] += 1
    assert outcomes["error"] > 10 and outcomes["converted"] > 10, outcomes


# ---- the reproductions of issue 23, each of which gave a traceback or hung before

@pytest.mark.parametrize("value", ["1e-320", "5e-324", "1e-300", "1e308", "1e300", "0.00001", "11", "nan", "-1"])
def test_a_frame_time_outside_a_tenth_of_a_millisecond_to_ten_seconds_is_refused_in_one_short_line(value):
    text, _ = capture_bvh(build_skeleton("poser", "T", seed=1), smooth_pose(6, seed=1), frame_time=1 / 120)
    with pytest.raises(BvhFormatError, match=r"'Frame Time:' must be seconds per frame from 0\.0001 to 10") as info:
        parse_bvh(re.sub(r"Frame Time:.*", "Frame Time: " + value, text), "fuzz.bvh")
    assert len(str(info.value)) < 250             # 1e300 used to print a 300-digit number


@pytest.mark.parametrize("where, digit", [("Frames:", "²"), ("CHANNELS", "³"), ("Frames:", "３")])
def test_counts_in_digits_other_than_ascii_are_refused_in_one_line(where, digit):
    lines = small_bvh(4).splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.strip().startswith(where))
    head = lines[i].split()
    lines[i] = " ".join([head[0], digit] + head[2:])
    with pytest.raises(BvhFormatError, match="must"):
        parse_bvh("\n".join(lines), "fuzz.bvh")


def _chain(n: int, name: str = "joint") -> str:
    return ("HIERARCHY\nROOT root\n{\nOFFSET 0 0 0\nCHANNELS 0\n" + f"JOINT {name}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n}}\n" * n
            + "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n\n")


def test_many_joints_of_one_name_are_named_apart_in_linear_time():
    t0 = time.perf_counter()
    motion = parse_bvh(_chain(1999), "dup.bvh")      # 3,000 took 106 s before; 1,999 take milliseconds
    assert time.perf_counter() - t0 < HANG_GUARD_S
    assert len(set(motion.names)) == 2000 and motion.names[1:4] == ("joint", "joint.001", "joint.002")
    assert motion.names[-1] == "joint.1998"


def test_a_literal_suffixed_name_is_not_given_twice():
    text = _chain(2).replace("JOINT joint\n", "JOINT joint.001\n", 1) + ""
    motion = parse_bvh(text.replace("CHANNELS 0\n}\nMOTION", "CHANNELS 0\n}\nJOINT joint\n{\nOFFSET 0 1 0\n"
                                    "CHANNELS 0\n}\nMOTION", 1), "dup.bvh")
    assert len(set(motion.names)) == len(motion.names), motion.names


@pytest.mark.parametrize("data", [_chain(10_000).encode(),
                                  ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\n" + "JOINT a {\n" * 5_000_000).encode()],
                         ids=["10,000 duplicate names", "50 MB of JOINT lines"])
def test_an_oversize_hierarchy_is_refused_in_one_line_within_seconds(data):
    t0 = time.perf_counter()
    with pytest.raises(BvhFormatError, match=r"more than 2000 joints: this is not a motion capture skeleton"):
        parse_bvh(data, "big.bvh")
    assert time.perf_counter() - t0 < 10.0          # 10,000 names / 50 MB never finished before


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be"])
def test_a_utf16_capture_is_read(encoding):
    assert parse_bvh(small_bvh(4).encode(encoding), "wide.bvh").num_joints == parse_bvh(small_bvh(4)).num_joints


def test_a_file_of_nuls_says_it_is_not_text():
    with pytest.raises(BvhFormatError, match="control characters"):
        parse_bvh(b"\x00\x01" * 50, "binary.bvh")
