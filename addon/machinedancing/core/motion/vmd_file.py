# SPDX-License-Identifier: GPL-3.0-or-later
"""VMD (MikuMikuDance motion) files: read and write every section, byte-identically.

File layout (little-endian throughout)::

    header        30-byte signature field: "Vocaloid Motion Data 0002" (v2) or
                  "Vocaloid Motion Data file" (v1, MMD before the multi-model
                  versions), NUL-padded; then the model name: 20 bytes (v2) or 10 (v1)
    bone keys     u32 count, then 111-byte records: name 15 (cp932), frame u32,
                  location xyz f32, rotation quaternion xyzw f32, interpolation 64 bytes
    morph keys    u32 count, then 23-byte records: name 15, frame u32, weight f32
    camera keys   u32 count, then 61-byte records: frame u32, distance f32,
                  position xyz f32, rotation xyz f32 (radians), interpolation 24 bytes,
                  view angle u32 (degrees), perspective u8 (0 = perspective on)
    light keys    u32 count, then 28-byte records: frame u32, colour rgb f32, direction xyz f32
    self-shadow   u32 count, then 9-byte records: frame u32, mode u8, distance f32
    property      u32 count, then variable records: frame u32, show u8, IK count u32,
    frames        then per IK bone: name 20 bytes (cp932) + enabled u8

v1 files differ only in the signature and the 10-byte model name.  A file may
end after any complete section (after the bone keys, after the morph keys, ...):
such a file is valid and is written back the same way (``VmdMotion.section_count``).
Bytes after the property frames are kept (``VmdMotion.trailing``).

Errors: anything malformed raises :class:`~..errors.VmdFormatError` naming the
file, the section and the byte offset.  The structure is checked first by
:func:`.vmd_layout.scan_vmd` (no numpy): counts are checked against the bytes
left before anything proportional to them is allocated.


The motion in memory (its arrays, tracks and names): :mod:`.vmd`.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..fileio import write_bytes_atomic
from .vmd import _FIXED_SECTIONS, _PROPERTY_HEAD, _U32_MAX, PropertyFrame, VmdMotion, _empty
from .vmd_layout import (IK_NAME_SIZE, MODEL_NAME_SIZE, SECTIONS, SIGNATURE_FIELD, SIGNATURE_V1, SIGNATURE_V2,
                         VmdLayout, read_vmd_bytes, scan_vmd)

__all__ = ["read_vmd", "parse_vmd", "serialize_vmd", "write_vmd"]


_U32 = struct.Struct("<I")


def read_vmd(path) -> VmdMotion:
    """Read a VMD file; bad input (missing, a directory, malformed) raises VmdFormatError."""
    path = Path(path)
    motion = parse_vmd(read_vmd_bytes(path), path=path)
    motion.path = path
    return motion


def parse_vmd(data: bytes, path=None, *, layout: VmdLayout | None = None) -> VmdMotion:
    """Parse the bytes of a VMD file (``path`` only names the file in errors).

    ``layout`` is the result of :func:`.vmd_layout.scan_vmd` on the same bytes,
    when the caller has already checked them.
    """
    if not isinstance(data, bytes):
        data = bytes(data)
    if layout is None:
        layout = scan_vmd(data, path)
    arrays = {}
    for (attr, dtype), (count, offset) in zip(_FIXED_SECTIONS, layout.sections):
        arrays[attr] = np.frombuffer(data, dtype=dtype, count=count, offset=offset) if count else _empty(dtype)
    properties = [PropertyFrame(p.frame, p.show, p.ik_names_raw, p.ik_states_raw) for p in layout.properties]
    trailing = data[layout.end:] if layout.section_count == len(SECTIONS) else b""
    return VmdMotion(signature=data[:SIGNATURE_FIELD], model_name_raw=data[SIGNATURE_FIELD:layout.header_end],
                     properties=properties, section_count=layout.section_count, trailing=trailing,
                     path=Path(path) if path is not None else None, **arrays)


def serialize_vmd(motion: VmdMotion) -> bytes:
    """The bytes of ``motion`` as a VMD file (byte-identical to the file it was read from).

    Sections are written up to ``motion.section_count`` or the last non-empty one,
    whichever is later; ``trailing`` bytes follow the property frames.
    """
    signature = bytes(motion.signature)
    if len(signature) != SIGNATURE_FIELD or not signature.startswith((SIGNATURE_V2, SIGNATURE_V1)):
        raise ValueError("signature must be the 30-byte VMD signature field")
    name_size = MODEL_NAME_SIZE[motion.version]
    if len(motion.model_name_raw) != name_size:
        raise ValueError(f"model_name_raw must be {name_size} bytes for a v{motion.version} VMD")
    arrays = [np.asarray(getattr(motion, attr)) for attr, _ in _FIXED_SECTIONS]
    for (attr, dtype), a in zip(_FIXED_SECTIONS, arrays):
        if a.dtype != dtype or a.ndim != 1:
            raise ValueError(f"motion.{attr} must be a 1-d array of vmd.{attr.upper()[:-1]}_DTYPE records")
    sizes = [a.shape[0] for a in arrays] + [len(motion.properties)]
    n_sections = max(1, min(6, int(motion.section_count)))
    for i, size in enumerate(sizes):
        if size:
            n_sections = max(n_sections, i + 1)
    if motion.trailing:
        n_sections = 6
    parts = [signature, bytes(motion.model_name_raw)]
    for i in range(min(n_sections, 5)):
        parts.append(_U32.pack(_check_u32(sizes[i], SECTIONS[i])))
        parts.append(np.ascontiguousarray(arrays[i]).tobytes())
    if n_sections == 6:
        parts.append(_U32.pack(_check_u32(len(motion.properties), SECTIONS[5])))
        for pf in motion.properties:
            if len(pf.ik_names_raw) != len(pf.ik_states_raw):
                raise ValueError(f"property frame {pf.frame}: IK names and states differ in number")
            parts.append(_PROPERTY_HEAD.pack(_check_u32(pf.frame, "property frame"), int(pf.show) & 0xFF,
                                             len(pf.ik_names_raw)))
            for raw, state in zip(pf.ik_names_raw, pf.ik_states_raw):
                raw = bytes(raw)
                if len(raw) != IK_NAME_SIZE:
                    raise ValueError(f"property frame {pf.frame}: IK name fields must be {IK_NAME_SIZE} bytes")
                parts.append(raw)
                parts.append(bytes((int(state) & 0xFF,)))
        parts.append(bytes(motion.trailing))
    return b"".join(parts)


def _check_u32(value: int, what: str) -> int:
    value = int(value)
    if not 0 <= value <= _U32_MAX:
        raise ValueError(f"{what}: {value} does not fit an unsigned 32-bit field")
    return value


def write_vmd(motion: VmdMotion, path) -> None:
    """Write ``motion`` to ``path`` atomically (a temporary file, then a rename)."""
    write_bytes_atomic(path, serialize_vmd(motion))
