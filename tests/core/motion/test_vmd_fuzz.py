# SPDX-License-Identifier: GPL-3.0-or-later
"""Fuzzing the VMD reader: every mutated file either reads (and writes back byte-identically)
or raises VmdFormatError naming the section and offset; nothing else escapes, nothing hangs."""
import struct
import time

import numpy as np
import pytest

from machinedancing.core.motion import curves, vmd, vmd_file
from machinedancing.core.cli.motion import vmd_summary
from machinedancing.core.errors import VmdFormatError
from vmd_builders import build_vmd, count_offsets, every_section_spec

HANG_GUARD_S = 1.0          # per case; generous (a case takes about a millisecond)
RECORD_SIZES = {"bones": 111, "morphs": 23, "cameras": 61, "lights": 28, "shadows": 9, "properties": 9}
ERROR_SECTIONS = set(vmd.SECTIONS) | {"header"}


def _name_fields(spec: dict) -> list[tuple[int, int]]:
    """(offset, size) of every name field of ``build_vmd(**spec)``: model, bones, morphs, IK names."""
    offsets = count_offsets(spec)
    fields = [(30, 20 if spec["version"] == 2 else 10)]
    fields += [(offsets["bones"] + 4 + 111 * i, 15) for i in range(len(spec["bones"]))]
    fields += [(offsets["morphs"] + 4 + 23 * i, 15) for i in range(len(spec["morphs"]))]
    p = offsets["properties"] + 4
    for rec in spec["properties"]:
        p += 9
        for _ in rec["ik"]:
            fields.append((p, 20))
            p += 21
    return fields


def _ik_count_fields(spec: dict) -> list[int]:
    p = count_offsets(spec)["properties"] + 4
    out = []
    for rec in spec["properties"]:
        out.append(p + 5)
        p += 9 + 21 * len(rec["ik"])
    return out


class Mutator:
    def __init__(self, spec: dict, seed: int):
        self.data = build_vmd(**spec)
        self.counts = count_offsets(spec)
        self.names = _name_fields(spec)
        self.ik_counts = _ik_count_fields(spec)
        self.rng = np.random.default_rng(seed)

    def truncate(self, d: bytes) -> bytes:
        return d[:int(self.rng.integers(0, len(d) + 1))]

    def flip(self, d: bytes) -> bytes:
        b = bytearray(d)
        for _ in range(int(self.rng.integers(1, 9))):
            i = int(self.rng.integers(0, len(b)))
            b[i] ^= int(self.rng.integers(1, 256))
        return bytes(b)

    def rewrite_count(self, d: bytes) -> bytes:
        rng = self.rng
        kind = list(self.counts)[int(rng.integers(0, len(self.counts)))]
        inner = kind == "properties" and rng.random() < 0.5
        off = self.ik_counts[int(rng.integers(0, len(self.ik_counts)))] if inner else self.counts[kind]
        if off + 4 > len(d):
            return d
        old = struct.unpack_from("<I", d, off)[0]
        fit = (len(d) - off - 4) // (21 if inner else RECORD_SIZES[kind])
        value = int(rng.choice([0, 1, old - 1, old + 1, 2 * old + 1, fit, fit + 1, 0xFFFFFFFF, 0x80000000,
                                int(rng.integers(0, 2 ** 32))])) % 2 ** 32
        return d[:off] + struct.pack("<I", value) + d[off + 4:]

    def random_name(self, d: bytes) -> bytes:
        off, size = self.names[int(self.rng.integers(0, len(self.names)))]
        if off + size > len(d):
            return d
        return d[:off] + bytes(int(v) for v in self.rng.integers(0, 256, size)) + d[off + size:]

    def splice(self, d: bytes) -> bytes:
        i = int(self.rng.integers(0, len(d) + 1))
        n = int(self.rng.integers(1, 40))
        if self.rng.random() < 0.5:
            return d[:i] + d[i + n:]
        return d[:i] + bytes(int(v) for v in self.rng.integers(0, 256, n)) + d[i:]

    def cases(self, n: int):
        ops = [self.truncate, self.flip, self.rewrite_count, self.random_name, self.splice]
        for k in range(n):
            d = ops[k % len(ops)](self.data)
            if k % 7 == 0:                                    # sometimes two mutations at once
                d = ops[int(self.rng.integers(0, len(ops)))](d)
            yield d


def _check_case(data: bytes, exercise: bool) -> str:
    t0 = time.perf_counter()
    try:
        motion = vmd_file.parse_vmd(data, path="fuzz.vmd")
    except VmdFormatError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith("fuzz.vmd, section ")
        assert exc.section in ERROR_SECTIONS and exc.offset is not None and 0 <= exc.offset <= len(data)
        outcome = "error"
    else:
        assert vmd_file.serialize_vmd(motion) == data
        if exercise:
            tracks = motion.bone_tracks()
            motion.morph_tracks()
            vmd_summary(motion)
            for name in motion.ik_names():
                assert motion.ik_enabled(name, np.array([0.0, 45.0])).shape == (2,)
            with np.errstate(all="ignore"):                  # flipped float bits may be NaN/inf
                loc, rot = curves.sample_tracks(list(tracks.values()), np.array([-1.0, 3.5, 40.0]))
            assert loc.shape == (3, len(tracks), 3) and rot.shape == (3, len(tracks), 4)
        outcome = "read"
    assert time.perf_counter() - t0 < HANG_GUARD_S
    return outcome


@pytest.mark.parametrize("version,seed,n_cases", [(2, 11, 1500), (1, 12, 700)])
def test_mutated_built_vmds_read_or_raise_the_clean_error(version, seed, n_cases):
    spec = every_section_spec(seed, version=version)
    outcomes = {"read": 0, "error": 0}
    for i, data in enumerate(Mutator(spec, seed).cases(n_cases)):
        outcomes[_check_case(data, exercise=i % 3 == 0)] += 1
    assert sum(outcomes.values()) == n_cases
    # the mutations reach both paths often
    assert outcomes["read"] > n_cases // 10 and outcomes["error"] > n_cases // 10, outcomes


def test_mutated_real_vmd_reads_or_raises_the_clean_error(shared_mmd):
    data = (shared_mmd / "magic_of_xyz.vmd").read_bytes()
    motion = vmd_file.parse_vmd(data)
    assert vmd_file.serialize_vmd(motion) == data
    # a spec-free mutator over the real bytes: truncations, flips, count rewrites at the real offsets
    rng = np.random.default_rng(7)
    c = motion.counts()
    offsets = [50]
    for section, size in zip(vmd.SECTIONS[:5], (111, 23, 61, 28, 9)):
        offsets.append(offsets[-1] + 4 + c[section] * size)
    outcomes = {"read": 0, "error": 0}
    for k in range(150):
        if k % 3 == 0:
            d = data[:int(rng.integers(0, len(data) + 1))]
        elif k % 3 == 1:
            b = bytearray(data)
            for i in rng.integers(0, len(b), size=4):
                b[int(i)] ^= 0xFF
            d = bytes(b)
        else:
            off = int(rng.choice(offsets))
            d = data[:off] + struct.pack("<I", int(rng.integers(0, 2 ** 32))) + data[off + 4:]
        outcomes[_check_case(d, exercise=False)] += 1
    assert outcomes["read"] > 10 and outcomes["error"] > 10, outcomes
