# SPDX-License-Identifier: GPL-3.0-or-later
"""Synthetic VMD files for tests, built byte by byte with ``struct``.

Independent of ``machinedancing.core.motion.vmd`` (so round-trip tests are not
circular).  Reusable by any test: ``from vmd_builders import build_vmd, ...``
(``tests/core`` is on ``sys.path`` when pytest runs these tests).

Records are plain dicts; :func:`build_vmd` writes them in the order given.
A bone record has ``name`` (str, or raw bytes), ``frame``, ``loc``, ``rot`` (x, y, z, w)
and either ``block`` (64 raw bytes) or ``curves`` (4 × (x1, y1, x2, y2), with
optional ``physics`` and ``tail`` for :func:`mmd_block`).
:func:`every_section_spec` makes a spec touching every section and the awkward
cases (names cut inside a multibyte character, 0xFD / NUL padding, undecodable
name bytes, duplicate and unsorted frames, raw interpolation garbage, MMD 9
physics bytes); ``build_vmd(**spec)`` turns it into bytes and
:func:`count_offsets` tells where its count fields are (for fuzzing).
"""
from __future__ import annotations

import struct

import numpy as np

SIG_V2 = b"Vocaloid Motion Data 0002"
SIG_V1 = b"Vocaloid Motion Data file"
LINEAR = (20, 20, 107, 107)
#: Name bytes that are not cp932: they decode with U+FFFD, which does not encode back.
UNDECODABLE_NAME = b"\x85\x40\x81\x20bad"
SECTION_ORDER = ("bones", "morphs", "cameras", "lights", "shadows", "properties")


def name_field(name, size: int, pad: bytes = b"\xfd") -> bytes:
    """``size`` bytes: raw bytes as given, or cp932 text + NUL + ``pad`` filling (cut at ``size``)."""
    raw = name if isinstance(name, bytes) else name.encode("cp932")
    if len(raw) >= size:
        return raw[:size]
    return raw + b"\0" + (pad * size)[:size - len(raw) - 1]


def mmd_block(curves, *, physics: tuple[int, int] | None = None, tail: int = 0) -> bytes:
    """A 64-byte bone interpolation block as MMD writes it.

    ``curves``: 4 rows (X, Y, Z, R) of x1, y1, x2, y2.  Row 0 lists all x1, then
    all y1, x2, y2 (channel-minor); row r is row 0 shifted left by r with ``tail``
    bytes filling the end.  ``physics``: replaces row 0 bytes 2, 3 (MMD 9's flag).
    """
    row = [curves[c][j] for j in range(4) for c in range(4)]
    rows = [row[r:] + [tail] * r for r in range(4)]
    if physics is not None:
        rows[0][2], rows[0][3] = physics
    return bytes(v for r in rows for v in r)


def bone_record(name, frame, loc=(0.0, 0.0, 0.0), rot=(0.0, 0.0, 0.0, 1.0), block: bytes | None = None,
                pad: bytes = b"\xfd") -> bytes:
    block = mmd_block([LINEAR] * 4) if block is None else block
    assert len(block) == 64
    return name_field(name, 15, pad) + struct.pack("<I3f4f", frame, *loc, *rot) + block


def morph_record(name, frame, weight, pad: bytes = b"\xfd") -> bytes:
    return name_field(name, 15, pad) + struct.pack("<If", frame, weight)


def camera_record(frame, distance, position, rotation, interp: bytes, fov: int, perspective: int) -> bytes:
    assert len(interp) == 24
    return struct.pack("<If3f3f", frame, distance, *position, *rotation) + interp + struct.pack("<IB", fov,
                                                                                                  perspective)


def light_record(frame, color, direction) -> bytes:
    return struct.pack("<I3f3f", frame, *color, *direction)


def shadow_record(frame, mode, distance) -> bytes:
    return struct.pack("<IBf", frame, mode, distance)


def property_record(frame, show, ik) -> bytes:
    """``ik``: list of (name (str or raw bytes), state byte)."""
    out = struct.pack("<IBI", frame, show, len(ik))
    for name, state in ik:
        out += name_field(name, 20) + bytes((state,))
    return out


def _record(kind: str, r: dict) -> bytes:
    if kind == "bones":
        block = r.get("block")
        if block is None:
            block = mmd_block(r.get("curves", [LINEAR] * 4), physics=r.get("physics"), tail=r.get("tail", 0))
        return bone_record(r["name"], r["frame"], r.get("loc", (0, 0, 0)), r.get("rot", (0, 0, 0, 1)),
                           block, r.get("pad", b"\xfd"))
    if kind == "morphs":
        return morph_record(r["name"], r["frame"], r["weight"], r.get("pad", b"\xfd"))
    if kind == "cameras":
        return camera_record(r["frame"], r["distance"], r["position"], r["rotation"], r["interp"], r["fov"],
                             r["perspective"])
    if kind == "lights":
        return light_record(r["frame"], r["color"], r["direction"])
    if kind == "shadows":
        return shadow_record(r["frame"], r["mode"], r["distance"])
    return property_record(r["frame"], r["show"], r["ik"])


def build_vmd(*, version: int = 2, model_name="テストモデル", bones=(), morphs=(), cameras=(), lights=(),
              shadows=(), properties=(), sections: int = 6, trailing: bytes = b"",
              signature_padding: bytes = b"\0") -> bytes:
    """The bytes of a VMD with the given records; only the first ``sections`` sections are written."""
    sig = SIG_V2 if version == 2 else SIG_V1
    out = [(sig + signature_padding * 30)[:30], name_field(model_name, 20 if version == 2 else 10)]
    lists = dict(bones=bones, morphs=morphs, cameras=cameras, lights=lights, shadows=shadows,
                 properties=properties)
    for kind in SECTION_ORDER[:sections]:
        records = lists[kind]
        out.append(struct.pack("<I", len(records)))
        out.extend(_record(kind, r) for r in records)
    for kind in SECTION_ORDER[sections:]:
        assert not lists[kind], f"{kind} given but the file ends before that section"
    if trailing:
        assert sections == 6
        out.append(trailing)
    return b"".join(out)


def count_offsets(spec: dict) -> dict[str, int]:
    """Byte offset of each present section's count field in ``build_vmd(**spec)``."""
    offsets = {}
    off = 30 + (20 if spec.get("version", 2) == 2 else 10)
    for kind in SECTION_ORDER[:spec.get("sections", 6)]:
        offsets[kind] = off
        off += 4 + sum(len(_record(kind, r)) for r in spec.get(kind, ()))
    return offsets


def every_section_spec(seed: int = 0, *, version: int = 2, n_keys: int = 6) -> dict:
    """A spec (kwargs for :func:`build_vmd`) with records in every section and the awkward cases."""
    rng = np.random.default_rng(seed)

    def f32(*shape):
        return tuple(float(v) for v in np.float32(rng.normal(size=shape)))

    def curves():
        return [tuple(int(v) for v in rng.integers(0, 128, 4)) for _ in range(4)]

    def unit_quat():
        q = rng.normal(size=4)
        return tuple(float(v) for v in np.float32(q / np.linalg.norm(q)))

    bones = []
    names = ["センター", "左足ＩＫ", "右ひじ", "上半身2"]
    for name in names:
        for k in rng.permutation(n_keys):                      # unsorted frames
            bones.append(dict(name=name, frame=int(k * 7 + rng.integers(0, 3)), loc=f32(3), rot=unit_quat(),
                              curves=curves(), physics=(0, 0) if k % 2 else None))
    # a name cut inside a multibyte character by the 15-byte field (8 chars = 16 bytes)
    bones.append(dict(name="左人指３先端ＩＫ".encode("cp932")[:15], frame=3, loc=f32(3), rot=unit_quat(),
                      curves=curves(), physics=(99, 15), tail=1))
    # NUL padding instead of 0xFD
    bones.append(dict(name="頭", frame=0, loc=f32(3), rot=unit_quat(), pad=b"\0"))
    # NUL padding on a name seen before with 0xFD padding: the same bone
    bones.append(dict(name="センター", frame=1000, loc=f32(3), rot=unit_quat(), pad=b"\0"))
    # bytes that are not cp932 (they decode to U+FFFD, which cannot be encoded back),
    # and a block of random bytes everywhere
    bones.append(dict(name=UNDECODABLE_NAME, frame=5, loc=f32(3), rot=unit_quat(),
                      block=bytes(int(v) for v in rng.integers(0, 256, 64))))
    # two keys of one bone on one frame: the later one in the file wins
    bones.append(dict(name="首", frame=10, loc=(1.0, 2.0, 3.0), rot=(0.0, 0.0, 0.0, 1.0)))
    bones.append(dict(name="首", frame=10, loc=(4.0, 5.0, 6.0), rot=(0.0, 0.0, 0.0, 1.0)))
    bones.append(dict(name="首", frame=2, loc=(0.0, 0.0, 0.0), rot=(0.0, 0.0, 0.0, 1.0)))
    morphs = [dict(name=m, frame=int(f), weight=float(np.float32(rng.random())))
              for m in ("まばたき", "あ", "にやり２") for f in rng.permutation(n_keys)]
    morphs.append(dict(name="ウィンク右ウィンク右", frame=1, weight=0.5))     # 20 bytes: cut at 15
    cameras = [dict(frame=int(f), distance=float(np.float32(-45 + f)), position=f32(3), rotation=f32(3),
                    interp=bytes(int(v) for v in rng.integers(0, 128, 24)), fov=30 + int(f), perspective=int(f % 2))
               for f in range(n_keys)]
    lights = [dict(frame=int(f), color=(0.6, 0.6, 0.6), direction=f32(3)) for f in range(n_keys)]
    shadows = [dict(frame=int(f), mode=int(f % 3), distance=float(np.float32(0.01 * f))) for f in range(n_keys)]
    properties = [
        dict(frame=0, show=1, ik=[("左足ＩＫ", 1), ("右足ＩＫ", 1), ("左つま先ＩＫ", 1)]),
        dict(frame=30, show=1, ik=[("左足ＩＫ", 0), ("右足ＩＫ", 1)]),
        dict(frame=60, show=0, ik=[]),
        dict(frame=90, show=1, ik=[("左足ＩＫ", 2), (b"\x86\x40\x81\x7fjunk", 1)]),
    ]
    return dict(version=version, model_name="初音ミクVer2" if version == 2 else "ミク",
                bones=bones, morphs=morphs, cameras=cameras, lights=lights, shadows=shadows,
                properties=properties)


def every_section_vmd(seed: int = 0, *, version: int = 2, trailing: bytes = b"") -> bytes:
    """``build_vmd(**every_section_spec(seed, version=version), trailing=trailing)``."""
    return build_vmd(**every_section_spec(seed, version=version), trailing=trailing)
