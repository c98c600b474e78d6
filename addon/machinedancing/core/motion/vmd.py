# SPDX-License-Identifier: GPL-3.0-or-later
"""A VMD motion in memory: every section as numpy records over the file's bytes, per-name tracks.

Reading and writing the file (its layout, errors): :mod:`.vmd_file`.

Round trip: the fixed-size sections are kept as numpy structured arrays over the
file's own bytes (``BONE_DTYPE`` …), so raw name fields (with their NUL/0xFD
padding, or undecodable bytes), raw 64-byte interpolation blocks and raw float
bits all survive; ``serialize_vmd(parse_vmd(data)) == data`` for every
well-formed VMD.

Names are cp932 (Shift-JIS), cut at the first NUL; trailing 0xFD padding is
ignored and a multibyte character cut off by the field length is dropped.

Bone interpolation: the 64-byte block holds four 16-byte rows; row ``c`` starts
with channel ``c``'s curve at bytes ``16c, 16c+4, 16c+8, 16c+12`` = x1, y1, x2, y2
(channels X, Y, Z, rotation), the way MMD and mmd_tools read it.  (Row 0 bytes 2
and 3 are reused by MMD 9 as a physics flag, so they are not read.)  The curve
stored on key k shapes the segment from key k-1 to key k.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from ..errors import VmdFormatError
from .vmd_layout import (IK_NAME_SIZE, MODEL_NAME_SIZE, PROPERTY_HEAD, RECORD_SIZES, SECTIONS,
                         SIGNATURE_FIELD, SIGNATURE_V1, SIGNATURE_V2)

__all__ = [
    "SIGNATURE_V1", "SIGNATURE_V2", "BONE_DTYPE", "MORPH_DTYPE", "CAMERA_DTYPE", "LIGHT_DTYPE",
    "SHADOW_DTYPE", "SECTIONS", "BoneTrack", "MorphTrack", "PropertyFrame", "VmdMotion",
    "decode_name", "encode_name",
    "curves_from_blocks", "blocks_from_curves", "LINEAR_CURVE",
]

BONE_NAME_SIZE = 15

BONE_DTYPE = np.dtype([("name", "S15"), ("frame", "<u4"), ("location", "<f4", (3,)),
                       ("rotation", "<f4", (4,)), ("interpolation", "u1", (64,))])
MORPH_DTYPE = np.dtype([("name", "S15"), ("frame", "<u4"), ("weight", "<f4")])
CAMERA_DTYPE = np.dtype([("frame", "<u4"), ("distance", "<f4"), ("position", "<f4", (3,)),
                         ("rotation", "<f4", (3,)), ("interpolation", "u1", (24,)),
                         ("fov", "<u4"), ("perspective", "u1")])
LIGHT_DTYPE = np.dtype([("frame", "<u4"), ("color", "<f4", (3,)), ("direction", "<f4", (3,))])
SHADOW_DTYPE = np.dtype([("frame", "<u4"), ("mode", "u1"), ("distance", "<f4")])
assert (BONE_DTYPE.itemsize, MORPH_DTYPE.itemsize, CAMERA_DTYPE.itemsize,
        LIGHT_DTYPE.itemsize, SHADOW_DTYPE.itemsize) == RECORD_SIZES

_FIXED_SECTIONS = (("bones", BONE_DTYPE), ("morphs", MORPH_DTYPE), ("cameras", CAMERA_DTYPE),
                   ("lights", LIGHT_DTYPE), ("shadows", SHADOW_DTYPE))
_PROPERTY_HEAD = PROPERTY_HEAD
_U32_MAX = 0xFFFFFFFF

#: MMD's default (linear) curve, x1 y1 x2 y2 on the 0..127 grid.
LINEAR_CURVE = (20, 20, 107, 107)


# ---------------------------------------------------------------------------- names

def decode_name(raw: bytes) -> str:
    """Decode a cp932 name field: cut at the first NUL, ignore trailing 0xFD padding.

    A multibyte character cut off by the field length (a lone lead byte at the
    end) is dropped; any other undecodable byte becomes U+FFFD.  Never raises.
    """
    cut = bytes(raw).split(b"\0", 1)[0].rstrip(b"\xfd")
    try:
        return cut.decode("cp932")
    except UnicodeDecodeError as exc:
        if exc.start == len(cut) - 1 and "incomplete" in exc.reason:
            cut = cut[:-1]
        return cut.decode("cp932", errors="replace")


def encode_name(name: str, size: int, *, section: str = "bone keys") -> bytes:
    """A ``size``-byte cp932 name field as MMD writes it: the name, a NUL, then 0xFD padding.

    A name longer than the field is cut at ``size`` bytes (MMD matches names by
    their first bytes).  Raises VmdFormatError when cp932 cannot encode the name.
    """
    try:
        encoded = name.encode("cp932")
    except UnicodeEncodeError:
        raise VmdFormatError(f"the name {name!r} has characters that cp932 (Shift-JIS) cannot "
                             "encode; rename it with Japanese/ASCII characters", section=section) from None
    if len(encoded) >= size:
        return encoded[:size]
    return encoded + b"\0" + b"\xfd" * (size - len(encoded) - 1)


def _name_field(name: str, raw: bytes | None, size: int, section: str) -> bytes:
    """The raw field when it still decodes to ``name`` (keeps undecodable names exact), else encoded."""
    if raw is not None and len(raw) == size and decode_name(raw) == name:
        return bytes(raw)
    return encode_name(name, size, section=section)


# ---------------------------------------------------------------------------- interpolation

def curves_from_blocks(blocks: np.ndarray) -> np.ndarray:
    """Bezier control points ``(K, 4, 4)`` uint8 from raw 64-byte blocks ``(K, 64)``.

    ``[k, channel, :]`` = x1, y1, x2, y2 with channels X, Y, Z, rotation, read as
    MMD / mmd_tools do: channel c's values are bytes 16c, 16c+4, 16c+8, 16c+12.
    """
    blocks = np.asarray(blocks, dtype=np.uint8).reshape(-1, 4, 16)
    return np.ascontiguousarray(blocks[:, :, 0:16:4])


def blocks_from_curves(curves: np.ndarray) -> np.ndarray:
    """Canonical 64-byte blocks ``(K, 64)`` uint8 from control points ``(K, 4, 4)``.

    Row 0 is ``X_x1 Y_x1 Z_x1 R_x1  X_y1 .. R_y1  X_x2 .. R_x2  X_y2 .. R_y2`` and
    row r (1..3) is row 0 shifted left by r bytes with zeros filling the end, the
    layout MMD writes (readers of either row 0 or rows 1..3 get the same curves).
    Row 0's bytes 2, 3 hold Z_x1, R_x1 as MMD 7 writes them, except that the pair
    (99, 15), which MMD 9 reads as "physics off", is written as (0, 0) there.
    """
    curves = np.asarray(curves)
    if curves.ndim != 3 or curves.shape[1:] != (4, 4):
        raise ValueError(f"interpolation must have shape (K, 4, 4), got {curves.shape}")
    if np.any((curves < 0) | (curves > 127)):
        raise ValueError("interpolation control points must lie in 0..127")
    curves = curves.astype(np.uint8)
    k = curves.shape[0]
    row = curves.transpose(0, 2, 1).reshape(k, 16)      # index 4*j + c
    blocks = np.zeros((k, 4, 16), dtype=np.uint8)
    for r in range(4):
        blocks[:, r, :16 - r] = row[:, r:]
    flag = (blocks[:, 0, 2] == 99) & (blocks[:, 0, 3] == 15)
    blocks[flag, 0, 2:4] = 0
    return blocks.reshape(k, 64)


# ---------------------------------------------------------------------------- tracks

@dataclass
class BoneTrack:
    """The keys of one bone, sorted by frame (one key per frame).

    ``frames (K,)`` int64 VMD frames; ``locations (K, 3)`` float64 offsets from the
    rest position (MMD units); ``rotations (K, 4)`` float64 quaternions x, y, z, w
    (local, rest = identity; as stored, not normalised); ``interpolation (K, 4, 4)``
    uint8 ``[channel X, Y, Z, R][x1, y1, x2, y2]`` on 0..127: the curve on key k
    shapes the segment from key k-1 to key k (key 0's curve is unused).
    ``raw_name``: the 15-byte name field from the file (None for new tracks); it is
    written back instead of encoding ``name`` when it still decodes to ``name``.
    """

    name: str
    frames: np.ndarray
    locations: np.ndarray
    rotations: np.ndarray
    interpolation: np.ndarray
    raw_name: bytes | None = None

    @classmethod
    def linear(cls, name: str, frames, locations=None, rotations=None) -> "BoneTrack":
        """A track with MMD's default linear curves; missing locations are zero, rotations identity."""
        frames = np.asarray(frames, dtype=np.int64).reshape(-1)
        k = frames.shape[0]
        loc = np.zeros((k, 3)) if locations is None else np.asarray(locations, dtype=float).reshape(k, 3)
        if rotations is None:
            rot = np.zeros((k, 4))
            rot[:, 3] = 1.0
        else:
            rot = np.asarray(rotations, dtype=float).reshape(k, 4)
        interp = np.broadcast_to(np.array(LINEAR_CURVE, dtype=np.uint8), (k, 4, 4)).copy()
        return cls(name, frames, loc, rot, interp)

    def __len__(self) -> int:
        return int(np.asarray(self.frames).shape[0])


@dataclass
class MorphTrack:
    """The keys of one morph, sorted by frame: ``frames (K,)`` int64, ``weights (K,)`` float64."""

    name: str
    frames: np.ndarray
    weights: np.ndarray
    raw_name: bytes | None = None

    def __len__(self) -> int:
        return int(np.asarray(self.frames).shape[0])


@dataclass
class PropertyFrame:
    """One IK/show property frame.

    ``show`` and each IK state are the raw bytes (non-zero = shown / enabled);
    ``ik_names_raw`` are the 20-byte name fields.
    """

    frame: int
    show: int = 1
    ik_names_raw: list = field(default_factory=list)
    ik_states_raw: list = field(default_factory=list)

    @classmethod
    def make(cls, frame: int, show: bool = True, ik: Mapping[str, bool] | None = None) -> "PropertyFrame":
        """A property frame at ``frame`` switching the named IK bones on/off."""
        ik = dict(ik or {})
        return cls(int(frame), 1 if show else 0,
                   [encode_name(n, IK_NAME_SIZE, section="property frames") for n in ik],
                   [1 if on else 0 for on in ik.values()])

    @property
    def shown(self) -> bool:
        return self.show != 0

    @property
    def ik_names(self) -> list[str]:
        return [decode_name(raw) for raw in self.ik_names_raw]

    @property
    def ik_states(self) -> list[tuple[str, bool]]:
        """``[(IK bone name, enabled), ...]`` in file order."""
        return [(decode_name(raw), state != 0) for raw, state in zip(self.ik_names_raw, self.ik_states_raw)]

    def nbytes(self) -> int:
        return _PROPERTY_HEAD.size + len(self.ik_names_raw) * (IK_NAME_SIZE + 1)


def _empty(dtype: np.dtype) -> np.ndarray:
    return np.zeros(0, dtype=dtype)


def _group_by_name(raw_names: np.ndarray, frames: np.ndarray):
    """Group records by decoded name: yields ``(name, raw_name, record indices)``.

    Groups come in the order of their first record in the file; indices are
    sorted by frame, and of several records on one frame only the last in the
    file is kept.  ``raw_names``: ``(N, 15)`` uint8 name fields; ``frames``: ``(N,)``.
    """
    if raw_names.shape[0] == 0:
        return
    first, inverse = _unique_rows(raw_names)
    decoded_id: dict[str, int] = {}
    uniq_to_group = np.empty(first.shape[0], dtype=np.int64)
    group_first = []
    group_raw = []
    for u in np.argsort(first, kind="stable"):     # first appearance order
        name = decode_name(raw_names[first[u]].tobytes())
        if name not in decoded_id:
            decoded_id[name] = len(decoded_id)
            group_first.append(name)
            group_raw.append(raw_names[first[u]].tobytes())
        uniq_to_group[u] = decoded_id[name]
    group = uniq_to_group[inverse.reshape(-1)]
    frames = frames.astype(np.int64)
    # by group, then frame, then file order (frames are uint32: one int64 key, a stable sort)
    order = np.argsort((group << 32) | frames, kind="stable")
    g_sorted, f_sorted = group[order], frames[order]
    keep = np.ones(order.shape[0], dtype=bool)
    keep[:-1] = (g_sorted[1:] != g_sorted[:-1]) | (f_sorted[1:] != f_sorted[:-1])
    order, g_sorted = order[keep], g_sorted[keep]
    bounds = np.searchsorted(g_sorted, np.arange(len(group_first) + 1))
    for gid, name in enumerate(group_first):
        yield name, group_raw[gid], order[bounds[gid]:bounds[gid + 1]]


def _unique_rows(raw_names: np.ndarray):
    """``(first (U,), inverse (N,))`` of the distinct rows of ``raw_names (N, B)`` uint8 (B <= 16):
    the first record of each distinct row and each record's row number, rows in byte order.

    Each row is read as two big-endian 64-bit integers and those are sorted: a few times faster
    than sorting the S15 byte strings of a dance's 10^4 records.
    """
    n = raw_names.shape[0]
    padded = np.zeros((n, 16), dtype=np.uint8)
    padded[:, :raw_names.shape[1]] = raw_names
    hi, lo = padded.view(">u8").reshape(n, 2).T.astype(np.uint64)
    order = np.lexsort((lo, hi))            # stable: each row's first record comes first
    h, l = hi[order], lo[order]
    new = np.ones(n, dtype=bool)
    new[1:] = (h[1:] != h[:-1]) | (l[1:] != l[:-1])
    group = np.cumsum(new) - 1
    inverse = np.empty(n, dtype=np.int64)
    inverse[order] = group
    first = order[new]
    return first, inverse


# ---------------------------------------------------------------------------- the motion

@dataclass
class VmdMotion:
    """A VMD motion with every section.

    ``bones``, ``morphs``, ``cameras``, ``lights``, ``shadows``: structured arrays
    (``BONE_DTYPE`` … ``SHADOW_DTYPE``), one record per key in file order (read
    from a file they are read-only views of its bytes; copy before editing).
    ``properties``: :class:`PropertyFrame` list.  ``signature`` (30 bytes) and
    ``model_name_raw`` (20 or 10 bytes) are the raw header fields;
    ``section_count`` (1..6) how many sections the file had; ``trailing`` any
    bytes after the property frames.  Use :meth:`bone_tracks` /
    :meth:`morph_tracks` for per-name keys with decoded names.
    """

    signature: bytes = SIGNATURE_V2.ljust(SIGNATURE_FIELD, b"\0")
    model_name_raw: bytes = field(default_factory=lambda: encode_name("MachineDancing", 20, section="header"))
    bones: np.ndarray = field(default_factory=lambda: _empty(BONE_DTYPE))
    morphs: np.ndarray = field(default_factory=lambda: _empty(MORPH_DTYPE))
    cameras: np.ndarray = field(default_factory=lambda: _empty(CAMERA_DTYPE))
    lights: np.ndarray = field(default_factory=lambda: _empty(LIGHT_DTYPE))
    shadows: np.ndarray = field(default_factory=lambda: _empty(SHADOW_DTYPE))
    properties: list = field(default_factory=list)
    section_count: int = 6
    trailing: bytes = b""
    path: Path | None = None

    # -- header
    @property
    def version(self) -> int:
        """1 for the old "Vocaloid Motion Data file" header, 2 for "... 0002"."""
        return 1 if self.signature.startswith(SIGNATURE_V1) else 2

    @property
    def model_name(self) -> str:
        return decode_name(self.model_name_raw)

    # -- names per record
    def bone_names(self) -> list[str]:
        """Decoded name of every bone key record ``(N,)`` in file order."""
        return _decode_each(self.bones["name"])

    def morph_names(self) -> list[str]:
        """Decoded name of every morph key record in file order."""
        return _decode_each(self.morphs["name"])

    def bone_key_counts(self) -> dict[str, int]:
        """Number of key records per decoded bone name, in order of first appearance."""
        return _count_names(self.bones["name"])

    def morph_key_counts(self) -> dict[str, int]:
        """Number of key records per decoded morph name, in order of first appearance."""
        return _count_names(self.morphs["name"])

    # -- tracks
    def bone_tracks(self, names=None) -> dict[str, BoneTrack]:
        """One :class:`BoneTrack` per decoded bone name (first-appearance order).

        Keys are sorted by frame; if a bone has two keys on one frame, the later
        one in the file wins.  ``names``: only the tracks of these bones (a set or
        any container of decoded names), when the caller needs no others.
        """
        bones = self.bones
        if bones.shape[0] == 0:
            return {}
        raw = _raw_names(bones)
        groups = [g for g in _group_by_name(raw, bones["frame"]) if names is None or g[0] in names]
        if not groups:
            return {}
        # every wanted record gathered and converted at once, then split per bone (each track's
        # arrays are its own rows of these)
        rec = bones[np.concatenate([idx for _, _, idx in groups])]
        frames, locations = rec["frame"].astype(np.int64), rec["location"].astype(np.float64)
        rotations, curves = rec["rotation"].astype(np.float64), curves_from_blocks(rec["interpolation"])
        tracks = {}
        end = 0
        for name, raw_name, idx in groups:
            start, end = end, end + idx.shape[0]
            tracks[name] = BoneTrack(name, frames[start:end], locations[start:end], rotations[start:end],
                                     curves[start:end], raw_name)
        return tracks

    def morph_tracks(self) -> dict[str, MorphTrack]:
        """One :class:`MorphTrack` per decoded morph name (same ordering rules as bones)."""
        morphs = self.morphs
        if morphs.shape[0] == 0:
            return {}
        raw = _raw_names(morphs)
        return {name: MorphTrack(name, morphs["frame"][idx].astype(np.int64),
                                 morphs["weight"][idx].astype(np.float64), raw_name)
                for name, raw_name, idx in _group_by_name(raw, morphs["frame"])}

    # -- property frames
    def ik_names(self) -> list[str]:
        """IK bone names mentioned by any property frame, in order of first mention."""
        seen: dict[str, None] = {}
        for pf in self.properties:
            for name in pf.ik_names:
                seen.setdefault(name, None)
        return list(seen)

    def ik_enabled(self, ik_bone_name: str, frames) -> np.ndarray:
        """Whether IK bone ``ik_bone_name`` is on at ``frames (T,)`` (float): ``(T,)`` bool.

        A step function over the property frames that mention the bone (the state
        of the last such frame at or before each frame; before the first one its
        state holds, as MMD holds a track's first key).  Of two frames on one frame
        number the later in the file wins.  Never mentioned: always enabled.
        """
        frames = np.asarray(frames, dtype=float).reshape(-1)
        key_frames, states = [], []
        for order, pf in sorted(enumerate(self.properties), key=lambda p: (p[1].frame, p[0])):
            for name, on in pf.ik_states:
                if name == ik_bone_name:
                    if key_frames and key_frames[-1] == pf.frame:
                        states[-1] = on
                    else:
                        key_frames.append(pf.frame)
                        states.append(on)
        if not key_frames:
            return np.ones(frames.shape[0], dtype=bool)
        idx = np.searchsorted(np.asarray(key_frames, dtype=float), frames, side="right") - 1
        return np.asarray(states, dtype=bool)[np.clip(idx, 0, len(states) - 1)]

    # -- summary
    def frame_range(self) -> tuple[int, int] | None:
        """``(first, last)`` frame over every section's keys, or None when there are none."""
        lo, hi = None, None
        arrays = [self.bones["frame"], self.morphs["frame"], self.cameras["frame"],
                  self.lights["frame"], self.shadows["frame"],
                  np.array([pf.frame for pf in self.properties], dtype=np.int64)]
        for a in arrays:
            if a.shape[0]:
                a_lo, a_hi = int(a.min()), int(a.max())
                lo = a_lo if lo is None else min(lo, a_lo)
                hi = a_hi if hi is None else max(hi, a_hi)
        return None if lo is None else (lo, hi)

    def counts(self) -> dict[str, int]:
        """Records per section, keyed by :data:`SECTIONS` names."""
        return dict(zip(SECTIONS, (self.bones.shape[0], self.morphs.shape[0], self.cameras.shape[0],
                                   self.lights.shape[0], self.shadows.shape[0], len(self.properties))))

    # -- building
    @classmethod
    def from_bone_tracks(cls, tracks: Mapping[str, BoneTrack] | Iterable[BoneTrack],
                         model_name: str = "MachineDancing",
                         ik_enabled: Mapping[str, bool] | None = None,
                         morph_tracks: Mapping[str, MorphTrack] | Iterable[MorphTrack] | None = None,
                         ) -> "VmdMotion":
        """A writable v2 motion from bone tracks (and optional morph tracks).

        Each track's keys are written in its order with the canonical 64-byte
        interpolation block of its ``(K, 4, 4)`` curves (:func:`blocks_from_curves`);
        locations/rotations are stored as float32.  One property frame at frame 0
        shows the model and switches each IK bone in ``ik_enabled`` on/off (for
        example ``{"左足ＩＫ": False, ...}`` for pure FK keys).
        """
        def bone_fields(records, t, k):
            records["location"] = np.asarray(t.locations, dtype=float).reshape(k, 3)
            records["rotation"] = np.asarray(t.rotations, dtype=float).reshape(k, 4)
            records["interpolation"] = blocks_from_curves(np.asarray(t.interpolation).reshape(k, 4, 4))

        def morph_fields(records, m, k):
            records["weight"] = np.asarray(m.weights, dtype=float).reshape(k)

        bones = _pack_tracks(tracks, BONE_DTYPE, "bone", bone_fields)
        morphs = _empty(MORPH_DTYPE) if morph_tracks is None else _pack_tracks(
            morph_tracks, MORPH_DTYPE, "morph", morph_fields)
        return cls(model_name_raw=encode_name(model_name, MODEL_NAME_SIZE[2], section="header"),
                   bones=bones, morphs=morphs, properties=[PropertyFrame.make(0, True, ik_enabled)])


def _pack_tracks(tracks, dtype: np.dtype, kind: str, fill_fields) -> np.ndarray:
    """Records ``(N,)`` of ``dtype`` for the keys of ``tracks`` (a mapping or iterable), track by track.

    Name and frame fields are filled here; ``fill_fields(records, track, k)``
    fills the kind's own fields of the track's ``k`` records.
    """
    track_list = list(tracks.values()) if isinstance(tracks, Mapping) else list(tracks)
    records = np.zeros(sum(len(t) for t in track_list), dtype=dtype)
    start = 0
    for t in track_list:
        k = len(t)
        frames = np.asarray(t.frames).reshape(-1)
        _check_frames(frames, f"{kind} {t.name!r}")
        part = records[start:start + k]
        part["name"] = _name_field(t.name, t.raw_name, BONE_NAME_SIZE, f"{kind} keys")
        part["frame"] = frames
        fill_fields(part, t, k)
        start += k
    return records


def _check_frames(frames: np.ndarray, what: str) -> None:
    if frames.shape[0] and (np.any(frames < 0) or np.any(frames > _U32_MAX)
                            or not np.all(np.asarray(frames) == np.round(frames))):
        raise ValueError(f"{what}: frames must be whole numbers in 0..{_U32_MAX}")


def _raw_names(records: np.ndarray) -> np.ndarray:
    """The exact 15 name bytes of every record ``(N, 15)`` uint8 (numpy's S15 hides trailing NULs)."""
    return np.ascontiguousarray(records).view(np.uint8).reshape(records.shape[0], -1)[:, :BONE_NAME_SIZE]


def _decode_each(names: np.ndarray) -> list[str]:
    if names.shape[0] == 0:
        return []
    uniq, inverse = np.unique(names, return_inverse=True)
    decoded = [decode_name(u) for u in uniq]
    return [decoded[i] for i in inverse.reshape(-1)]


def _count_names(names: np.ndarray) -> dict[str, int]:
    if names.shape[0] == 0:
        return {}
    uniq, first, counts = np.unique(names, return_index=True, return_counts=True)
    out: dict[str, int] = {}
    for u in np.argsort(first, kind="stable"):
        name = decode_name(uniq[u])
        out[name] = out.get(name, 0) + int(counts[u])
    return out


# ---------------------------------------------------------------------------- reading


# ---------------------------------------------------------------------------- writing
