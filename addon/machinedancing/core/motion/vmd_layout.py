# SPDX-License-Identifier: GPL-3.0-or-later
"""The structure of a VMD file, checked without numpy.

:func:`scan_vmd` walks a VMD's header and sections (the layout is described in
:mod:`.vmd`) with ``struct`` only, checking every count against the bytes left
before anything proportional to it is touched, and returns where each section
lies.  :mod:`.vmd` builds its arrays on this layout; the CLI calls it first so
that a bad file is refused in milliseconds, before numpy is even imported.

Errors raise :class:`~..errors.VmdFormatError` naming the file, the section and
the byte offset.
"""
from __future__ import annotations

import struct

from ..errors import VmdFormatError

# Plain classes, not dataclasses, and no pathlib: this module is imported on
# the CLI's fast path for refusing bad files, where every import counts.

#: VMD frames per second (frame k plays at k / 30 s).
VMD_FPS = 30.0

SIGNATURE_V2 = b"Vocaloid Motion Data 0002"
SIGNATURE_V1 = b"Vocaloid Motion Data file"
SIGNATURE_FIELD = 30
MODEL_NAME_SIZE = {1: 10, 2: 20}
IK_NAME_SIZE = 20

#: The six sections in file order (the names used in error messages).
SECTIONS = ("bone keys", "morph keys", "camera keys", "light keys", "self-shadow keys",
            "property frames")
#: Record sizes in bytes of the five fixed-size sections, in file order.
RECORD_SIZES = (111, 23, 61, 28, 9)
PROPERTY_HEAD = struct.Struct("<IBI")   # frame, show, IK count
_U32 = struct.Struct("<I")


class RawPropertyFrame:
    """One property frame as stored: frame, show byte, 20-byte IK name fields, IK state bytes."""

    __slots__ = ("frame", "show", "ik_names_raw", "ik_states_raw")

    def __init__(self, frame: int, show: int, ik_names_raw: list, ik_states_raw: list):
        self.frame, self.show = frame, show
        self.ik_names_raw, self.ik_states_raw = ik_names_raw, ik_states_raw


class VmdLayout:
    """Where a well-formed VMD's parts lie.

    Attributes:
        version: 1 or 2 (header signature).
        header_end: byte offset just past the model name.
        sections: ``(count, offset of the first record)`` of each fixed section present.
        properties: the property frames (when the file has that section).
        section_count: how many sections the file holds (1..6; it may end after any).
        end: offset just past the last section; bytes from here on are trailing bytes.
    """

    __slots__ = ("version", "header_end", "sections", "properties", "section_count", "end")

    def __init__(self, version: int, header_end: int):
        self.version, self.header_end = version, header_end
        self.sections: list[tuple[int, int]] = []
        self.properties: list[RawPropertyFrame] = []
        self.section_count = 0
        self.end = header_end


def read_vmd_bytes(path) -> bytes:
    """The bytes of the file at ``path``; a missing file or a directory raises VmdFormatError."""
    try:
        with open(path, "rb") as f:
            return f.read()
    except FileNotFoundError:
        raise VmdFormatError("no such file; check the path", path=path, section="file", offset=0) from None
    except IsADirectoryError:
        raise VmdFormatError("is a directory, not a VMD file; give the .vmd file inside it",
                             path=path, section="file", offset=0) from None
    except OSError as exc:
        raise VmdFormatError(f"cannot be read ({exc.strerror or exc}); check its permissions",
                             path=path, section="file", offset=0) from None


def scan_vmd(data: bytes, path=None) -> VmdLayout:
    """Check the structure of a VMD's bytes and return its layout (``path`` only names it in errors)."""
    n = len(data)

    def fail(message: str, section: str, offset: int):
        raise VmdFormatError(message, path=path, section=section, offset=offset)

    if n == 0:
        fail("the file is empty (0 bytes), not a VMD motion", "header", 0)
    head = bytes(data[:len(SIGNATURE_V2)])
    if head == SIGNATURE_V2:
        version = 2
    elif head == SIGNATURE_V1:
        version = 1
    elif n < len(SIGNATURE_V2) and (SIGNATURE_V2.startswith(head) or SIGNATURE_V1.startswith(head)):
        fail(f"the file ends inside the header ({n} bytes); it is truncated", "header", n)
    else:
        fail("not a VMD motion: it does not start with 'Vocaloid Motion Data 0002' (or the old "
             "'Vocaloid Motion Data file'); give an MMD .vmd file", "header", 0)
    header_end = SIGNATURE_FIELD + MODEL_NAME_SIZE[version]
    if n < header_end:
        fail(f"the file ends inside the header ({n} of {header_end} bytes); it is truncated", "header", n)
    layout = VmdLayout(version=version, header_end=header_end)
    off = header_end
    for index, size in enumerate(RECORD_SIZES):
        section = SECTIONS[index]
        if off == n and index > 0:
            break                                         # the file ends after a complete section
        count = _read_count(data, off, section, fail)
        off += 4
        need = count * size
        if need > n - off:
            fail(f"{count} records of {size} bytes claimed ({need} bytes) but only "
                 f"{n - off} bytes are left; the file is truncated or damaged", section, off - 4)
        layout.sections.append((count, off))
        off += need
        layout.section_count = index + 1
    if layout.section_count == len(RECORD_SIZES) and off < n:
        layout.properties, off = _scan_properties(data, off, fail)
        layout.section_count += 1
    layout.end = off
    return layout


def _read_count(data: bytes, off: int, section: str, fail) -> int:
    left = len(data) - off
    if left < 4:
        fail(f"the file ends inside the record count ({left} of 4 bytes); it is truncated", section, off)
    return _U32.unpack_from(data, off)[0]


def _scan_properties(data: bytes, off: int, fail) -> tuple[list[RawPropertyFrame], int]:
    section = SECTIONS[5]
    n = len(data)
    count = _read_count(data, off, section, fail)
    off += 4
    if count * PROPERTY_HEAD.size > n - off:
        fail(f"{count} property frames claimed (at least {count * PROPERTY_HEAD.size} bytes) but only "
             f"{n - off} bytes are left; the file is truncated or damaged", section, off - 4)
    frames = []
    entry = IK_NAME_SIZE + 1
    for _ in range(count):
        if n - off < PROPERTY_HEAD.size:
            fail(f"the file ends inside a property frame ({n - off} of {PROPERTY_HEAD.size} bytes left); "
                 "it is truncated", section, off)
        frame, show, n_ik = PROPERTY_HEAD.unpack_from(data, off)
        off += PROPERTY_HEAD.size
        if n_ik * entry > n - off:
            fail(f"{n_ik} IK states claimed ({n_ik * entry} bytes) but only {n - off} bytes are left; "
                 "the file is truncated or damaged", section, off - 4)
        names = [bytes(data[p:p + IK_NAME_SIZE]) for p in range(off, off + n_ik * entry, entry)]
        states = list(data[off + IK_NAME_SIZE:off + n_ik * entry:entry])
        frames.append(RawPropertyFrame(frame, show, names, states))
        off += n_ik * entry
    return frames, off
