# SPDX-License-Identifier: GPL-3.0-or-later
"""BVH motion capture: read the hierarchy and the frames, pose the joints at any time.

A BVH file is a joint hierarchy (``ROOT`` / ``JOINT`` blocks with an ``OFFSET``
from the parent, a ``CHANNELS`` line, children and ``End Site`` leaves) and a
``MOTION`` block: ``Frames:``, ``Frame Time:`` and one line of channel values
per frame, in the order the channels are declared.

Conventions (those of Blender's importer and of most tools):

- every joint's channel order is read from its own ``CHANNELS`` line; the
  rotation channels compose in their written order: ``Zrotation Xrotation
  Yrotation`` is ``R = Rz · Rx · Ry`` (degrees, right-handed, intrinsic);
- position channels give the joint's position in its parent's frame, replacing
  the ``OFFSET`` components they name (the root's offset is its rest position);
- the rest pose is every channel at zero (so every joint's rest world rotation
  is the identity and the offsets alone give the rest shape);
- ``CHANNELS 0`` is a joint that never moves (Blender's exporter writes one as
  a dummy root); a joint without a ``CHANNELS`` line is an error.

Joints keep the file's order (parents before children).  Quaternions are
x, y, z, w (see :mod:`.quat`).  Coordinates and units are the file's own: no
axis is changed here (:mod:`.bvh_retarget` does that).

Bad input raises :class:`~..errors.BvhFormatError`: one line naming the file,
the line and what to do.  Nothing is allocated from a count read from the file
before the numbers are there.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import quat
from ..errors import BvhFormatError

__all__ = ["CHANNEL_NAMES", "BvhMotion", "read_bvh", "parse_bvh"]

#: The channel names a CHANNELS line may use (compared without case).
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CANONICAL = {c.lower(): c for c in CHANNEL_NAMES}
_AXIS = {"X": 0, "Y": 1, "Z": 2}
_FIX = "export the capture again as BVH, or repair the file in a text editor"
#: Largest magnitude accepted for an offset or a channel value (file units, degrees).
MAX_VALUE = 1e9
#: The seconds per frame a capture may have: 10,000 frames a second to one frame every 10 s.
FRAME_TIME_RANGE = (1e-4, 10.0)
#: Most joints a hierarchy may have (captures have 20-100; a file with more is damaged or not a capture).
MAX_JOINTS = 2000


@dataclass(frozen=True)
class BvhMotion:
    """A parsed BVH file.

    Attributes:
        names: J joint names in file order (parents before children); a repeated name
            gets ``.001``, ``.002``... as Blender's importer does.
        parents: (J,) int index of each joint's parent, -1 for roots.
        offsets: (J, 3) rest offset of each joint from its parent (a root's: its rest position).
        channels: per joint, its channel names as written (canonical case), e.g.
            ``("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")``.
        channel_start: (J,) column of each joint's first channel in ``values``.
        end_sites: (J, 3) offset of each joint's ``End Site`` (NaN where it has none).
        frame_time: seconds per frame.
        values: (F, C) float64 channel values of every frame (degrees, file units).
        path: the file read, or None.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_start: np.ndarray
    end_sites: np.ndarray
    frame_time: float
    values: np.ndarray
    path: Path | None = None

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (self.num_frames - 1) * self.frame_time

    def index(self, name: str) -> int:
        """Index of a joint by name (ValueError if absent)."""
        return self.names.index(name)

    def children(self, j: int) -> list[int]:
        """Indices of joint j's children."""
        return [int(k) for k in np.flatnonzero(self.parents == j)]

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions with every channel at zero (file units)."""
        pos = np.zeros((self.num_joints, 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] if p < 0 else pos[p] + self.offsets[j]
        return pos

    # ---- posing
    def local_transforms(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local rotations and positions of every joint from frames of channel values.

        Args:
            rows: (T, C) channel values (rows of ``values``).

        Returns:
            rotations (T, J, 4) relative to the parent, positions (T, J, 3) in the parent's frame.
        """
        rows = np.asarray(rows, dtype=float)
        T = rows.shape[0]
        rot = quat.identity((T, self.num_joints))
        pos = np.broadcast_to(self.offsets, (T, self.num_joints, 3)).copy()
        for j, names in enumerate(self.channels):
            start = int(self.channel_start[j])
            q = None
            for k, name in enumerate(names):
                v = rows[:, start + k]
                axis = _AXIS[name[0]]
                if name.endswith("position"):
                    pos[:, j, axis] = v
                    continue
                half = np.radians(v) * 0.5
                r = np.zeros((T, 4))
                r[:, axis] = np.sin(half)
                r[:, 3] = np.cos(half)
                q = r if q is None else quat.multiply(q, r)
            if q is not None:
                rot[:, j] = q
        return rot, pos

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local rotations (T, J, 4) and positions (T, J, 3) at ``times (T,)`` seconds.

        Between frames rotations are interpolated by normalised lerp (shorter arc) and
        positions linearly; times outside the capture hold its first / last frame.
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        x = np.clip(times / self.frame_time, 0.0, self.num_frames - 1.0)
        i0 = np.floor(x).astype(np.int64)
        i1 = np.minimum(i0 + 1, self.num_frames - 1)
        w = x - i0
        rot0, pos0 = self.local_transforms(self.values[i0])
        between = w > 1e-9
        if not np.any(between):
            return rot0, pos0
        rot1, pos1 = self.local_transforms(self.values[i1[between]])
        wb = w[between]
        rot0[between] = quat.nlerp(rot0[between], rot1, wb[:, None])
        pos0[between] += wb[:, None, None] * (pos1 - pos0[between])
        return rot0, pos0

    def forward_kinematics(self, rotations: np.ndarray, positions: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
        """World joint positions (T, J, 3) and rotations (T, J, 4) from local transforms.

        ``R_j = R_parent ⊗ q_j`` and ``p_j = p_parent + R_parent · t_j``.
        """
        T = rotations.shape[0]
        wpos = np.empty((T, self.num_joints, 3))
        wrot = np.empty((T, self.num_joints, 4))
        for j, p in enumerate(self.parents):
            if p < 0:
                wpos[:, j] = positions[:, j]
                wrot[:, j] = rotations[:, j]
            else:
                wpos[:, j] = wpos[:, p] + quat.rotate(wrot[:, p], positions[:, j])
                wrot[:, j] = quat.multiply(wrot[:, p], rotations[:, j])
        return wpos, wrot


# --------------------------------------------------------------------------- reading

def read_bvh(path) -> BvhMotion:
    """Read a BVH file (see the module docstring). Raises :class:`BvhFormatError`."""
    path = Path(path)
    if path.is_dir():
        raise BvhFormatError("is a folder, not a BVH file; give the .bvh file itself", path=path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise BvhFormatError("no such file; check the path", path=path) from None
    return parse_bvh(data, path)


def _decode(data) -> str:
    if isinstance(data, str):
        return data
    if data[:2] in (b"\xff\xfe", b"\xfe\xff") or (len(data) >= 2 and b"\x00" in data[:2]):
        try:       # UTF-16 (a byte-order mark, or NULs between ASCII letters): the text some editors save
            return data.decode("utf-16" if data[:2] in (b"\xff\xfe", b"\xfe\xff")
                               else ("utf-16-le" if data[1:2] == b"\x00" else "utf-16-be"))
        except UnicodeDecodeError:
            pass
    for encoding in ("utf-8-sig", "cp932"):
        try:
            return data.decode(encoding)
        except UnicodeDecodeError:
            continue
    return data.decode("latin-1")


def _finite_numbers(tokens: list[str], what: str, path, line: int) -> np.ndarray:
    try:
        values = np.array([float(t) for t in tokens])
    except ValueError:
        raise BvhFormatError(f"{what} must be numbers, got {' '.join(tokens)!r}; {_FIX}",
                             path=path, line=line) from None
    if not np.all(np.isfinite(values)) or np.any(np.abs(values) > MAX_VALUE):
        raise BvhFormatError(f"{what} must be finite numbers below {MAX_VALUE:g}, got {' '.join(tokens)!r}; "
                             f"{_FIX}", path=path, line=line)
    return values


class _Hierarchy:
    """The joints read so far, and the blocks still open."""

    def __init__(self, path):
        self.path = path
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[np.ndarray | None] = []
        self.channels: list[tuple[str, ...] | None] = []
        self.end_sites: list[np.ndarray | None] = []
        self.taken: dict[str, int] = {}    # name -> the last suffix tried for it (linear-time unique names)
        self.open: list[tuple[str, int, int]] = []   # (kind "joint" | "end", joint index, line)
        self.pending: tuple[str, int, int] | None = None   # declared, waiting for its "{"

    def error(self, message: str, line: int):
        raise BvhFormatError(message, path=self.path, line=line)

    def declare_joint(self, kind: str, name: str, line: int) -> None:
        if self.pending is not None:
            self.error(f"a '{{' is missing after line {self.pending[2]}; {_FIX}", line)
        if not name:
            self.error(f"{kind} without a name; {_FIX}", line)
        if kind == "JOINT" and not self.open:
            self.error(f"JOINT {name} is outside any ROOT block; {_FIX}", line)
        if kind == "ROOT" and self.open:
            self.error(f"ROOT {name} inside another joint's block (a '}}' is missing before it); {_FIX}", line)
        if self.open and self.open[-1][0] == "end":
            self.error(f"JOINT {name} inside an End Site block; {_FIX}", line)
        if len(self.names) >= MAX_JOINTS:
            self.error(f"more than {MAX_JOINTS} joints: this is not a motion capture skeleton (the file is "
                       f"damaged or generated); {_FIX}", line)
        self.names.append(self._unique(name))
        self.parents.append(self.open[-1][1] if self.open else -1)
        self.offsets.append(None)
        self.channels.append(None)
        self.end_sites.append(None)
        self.pending = ("joint", len(self.names) - 1, line)

    def _unique(self, name: str) -> str:
        """``name``, or ``name.001``, ``name.002``... if taken (as Blender's importer names them).

        Each name remembers the last suffix it was given, so N equal names cost O(N), not O(N²).
        """
        if name not in self.taken:
            self.taken[name] = 0
            return name
        n = self.taken[name]
        while True:
            n += 1
            unique = f"{name}.{n:03d}"
            if unique not in self.taken:
                self.taken[name] = n
                self.taken[unique] = 0
                return unique

    def declare_end_site(self, line: int) -> None:
        if self.pending is not None:
            self.error(f"a '{{' is missing after line {self.pending[2]}; {_FIX}", line)
        if not self.open or self.open[-1][0] != "joint":
            self.error(f"End Site outside a joint block; {_FIX}", line)
        self.pending = ("end", self.open[-1][1], line)

    def open_block(self, line: int) -> None:
        if self.pending is None:
            self.error(f"'{{' without a ROOT, JOINT or End Site before it; {_FIX}", line)
        self.open.append(self.pending)
        self.pending = None

    def close_block(self, line: int) -> None:
        if self.pending is not None:
            self.error(f"a '{{' is missing after line {self.pending[2]}; {_FIX}", line)
        if not self.open:
            self.error(f"'}}' without an open block; {_FIX}", line)
        kind, j, opened = self.open.pop()
        if kind == "end":
            if self.end_sites[j] is None:
                self.error(f"the End Site of joint {self.names[j]} (line {opened}) has no OFFSET; {_FIX}", line)
            return
        if self.offsets[j] is None:
            self.error(f"joint {self.names[j]} (line {opened}) has no OFFSET line; {_FIX}", line)
        if self.channels[j] is None:
            self.error(f"joint {self.names[j]} (line {opened}) has no CHANNELS line (a joint that never "
                       f"moves needs 'CHANNELS 0'); {_FIX}", line)

    def current(self, keyword: str, line: int) -> tuple[str, int]:
        if self.pending is not None:
            self.error(f"a '{{' is missing after line {self.pending[2]}; {_FIX}", line)
        if not self.open:
            self.error(f"{keyword} outside any joint block; {_FIX}", line)
        kind, j, _ = self.open[-1]
        return kind, j

    def set_offset(self, tokens: list[str], line: int) -> None:
        kind, j = self.current("OFFSET", line)
        if len(tokens) != 3:
            self.error(f"OFFSET needs three numbers, got {len(tokens)}; {_FIX}", line)
        values = _finite_numbers(tokens, "OFFSET values", self.path, line)
        if kind == "end":
            if self.end_sites[j] is not None:
                self.error(f"a second OFFSET in the End Site of joint {self.names[j]}; {_FIX}", line)
            self.end_sites[j] = values
        else:
            if self.offsets[j] is not None:
                self.error(f"a second OFFSET for joint {self.names[j]}; {_FIX}", line)
            self.offsets[j] = values

    def set_channels(self, tokens: list[str], line: int) -> None:
        kind, j = self.current("CHANNELS", line)
        if kind == "end":
            self.error(f"CHANNELS inside an End Site block (an End Site does not move); {_FIX}", line)
        if self.channels[j] is not None:
            self.error(f"a second CHANNELS line for joint {self.names[j]}; {_FIX}", line)
        if not tokens or not _is_count(tokens[0]):
            self.error(f"CHANNELS must start with the number of channels (0 to 6), got "
                       f"{' '.join(tokens)!r}; {_FIX}", line)
        count = int(tokens[0])
        names = tokens[1:]
        if count > 6 or len(names) != count:
            self.error(f"CHANNELS says {count} channels but names {len(names)} ({' '.join(names) or 'none'}); "
                       f"a joint has at most 6: {' '.join(CHANNEL_NAMES)}; {_FIX}", line)
        canonical = []
        for n in names:
            c = _CANONICAL.get(n.lower())
            if c is None:
                self.error(f"unknown channel {n!r} for joint {self.names[j]}; channels are "
                           f"{', '.join(CHANNEL_NAMES)}; {_FIX}", line)
            if c in canonical:
                self.error(f"channel {c} named twice for joint {self.names[j]}; {_FIX}", line)
            canonical.append(c)
        self.channels[j] = tuple(canonical)


def _is_count(token: str) -> bool:
    """Whether ``token`` is a whole number in ASCII digits (``str.isdigit`` also takes ``²``, which int() refuses)."""
    return token.isascii() and token.isdigit() and len(token) <= 18


def _parse_hierarchy(lines: list[str], path) -> tuple[_Hierarchy, int]:
    """Parse up to the MOTION line; returns the hierarchy and the index of the line after MOTION."""
    h = _Hierarchy(path)
    first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if first is None:
        raise BvhFormatError(f"the file is empty; {_FIX}", path=path)
    if lines[first].split()[0].upper() != "HIERARCHY":
        if any(ord(c) < 9 for c in lines[first][:200]):
            raise BvhFormatError("the file holds control characters (NULs): a binary file, or text in an encoding "
                                 "other than UTF-8, UTF-16 or Shift-JIS; save the BVH as UTF-8 text",
                                 path=path, line=first + 1)
        raise BvhFormatError("not a BVH file (it does not start with HIERARCHY); choose a .bvh motion "
                             "capture file", path=path, line=first + 1)
    for i in range(first + 1, len(lines)):
        tokens = lines[i].split()
        if not tokens:
            continue
        line = i + 1
        head = tokens[0].upper()
        if head in ("ROOT", "JOINT"):
            rest = tokens[1:]
            brace = bool(rest) and rest[-1] == "{"
            h.declare_joint(head, " ".join(rest[:-1] if brace else rest), line)
            if brace:
                h.open_block(line)
        elif head == "END":
            if len(tokens) < 2 or tokens[1].upper() != "SITE":
                h.error(f"'End' must be followed by 'Site'; {_FIX}", line)
            h.declare_end_site(line)
            if tokens[-1] == "{":
                h.open_block(line)
        elif head == "{":
            h.open_block(line)
        elif head == "}":
            for _ in tokens:
                if _ != "}":
                    h.error(f"unexpected {_!r} after '}}'; {_FIX}", line)
                h.close_block(line)
        elif head == "OFFSET":
            h.set_offset(tokens[1:], line)
        elif head == "CHANNELS":
            h.set_channels(tokens[1:], line)
        elif head == "MOTION":
            if h.pending is not None or h.open:
                what = h.names[h.open[-1][1]] if h.open else h.names[h.pending[1]]
                h.error(f"MOTION before the hierarchy is closed (the block of {what} lacks its '}}'); {_FIX}",
                        line)
            if not h.names:
                h.error(f"MOTION before any ROOT joint; {_FIX}", line)
            return h, i + 1
        else:
            h.error(f"unexpected {tokens[0]!r} in the HIERARCHY block (expected ROOT, JOINT, End Site, "
                    f"OFFSET, CHANNELS, braces or MOTION); {_FIX}", line)
    where = "the hierarchy has no joint" if not h.names else "the file ends before its MOTION block"
    raise BvhFormatError(f"{where}; {_FIX}", path=path, line=len(lines))


def _header_value(lines: list[str], i: int, label: str, path) -> tuple[str, int]:
    """(the value after ``label`` on the next non-empty line, the index of the line after it)."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise BvhFormatError(f"the MOTION block ends before its '{label}' line (the file is cut short); {_FIX}",
                             path=path, line=len(lines))
    text = lines[i].strip()
    if not text.lower().startswith(label.lower()):
        raise BvhFormatError(f"expected '{label} …' in the MOTION block, got {text[:40]!r}; {_FIX}",
                             path=path, line=i + 1)
    return text[len(label):].strip(), i + 1


def _locate_bad_number(lines: list[str], start: int, path) -> BvhFormatError:
    for i in range(start, len(lines)):
        for tok in lines[i].split():
            try:
                ok = abs(float(tok)) <= MAX_VALUE
            except ValueError:
                ok = False
            if not ok:
                return BvhFormatError(f"frame data must be finite numbers below {MAX_VALUE:g}, got {tok[:30]!r}; "
                                      f"{_FIX}", path=path, line=i + 1)
    return BvhFormatError(f"frame data must be numbers; {_FIX}", path=path)


def parse_bvh(data, path=None) -> BvhMotion:
    """Parse the bytes (or text) of a BVH file. Raises :class:`BvhFormatError`."""
    text = _decode(data)
    lines = text.splitlines()
    h, i = _parse_hierarchy(lines, path)
    value, i = _header_value(lines, i, "Frames:", path)
    if not _is_count(value):
        raise BvhFormatError(f"'Frames:' must be a whole number of frames, got {value[:30]!r}; {_FIX}",
                             path=path, line=i)
    n_frames = int(value)
    if n_frames < 1:
        raise BvhFormatError("the capture has no frames ('Frames: 0'); export a motion with at least one frame",
                             path=path, line=i)
    value, i = _header_value(lines, i, "Frame Time:", path)
    try:
        frame_time = float(value)
    except ValueError:
        frame_time = float("nan")
    low, high = FRAME_TIME_RANGE
    if not low <= frame_time <= high:          # also NaN
        raise BvhFormatError(f"'Frame Time:' must be seconds per frame from {low:g} to {high:g} (e.g. 0.0083333 "
                             f"for 120 fps), got {value[:30]!r}; {_FIX}", path=path, line=i)
    counts = [len(c) for c in h.channels]
    n_channels = int(sum(counts))
    tokens = "\n".join(lines[i:]).split()
    need = n_frames * n_channels
    if len(tokens) < need:
        complete = len(tokens) // n_channels if n_channels else 0
        raise BvhFormatError(
            f"the MOTION block holds {complete} complete frame(s) of the {n_frames} 'Frames:' declares "
            f"({n_channels} numbers per frame, {len(tokens)} found): the file is cut short or the count is "
            f"wrong; export it again, or set 'Frames: {complete}'", path=path, line=len(lines))
    try:
        values = np.array(tokens[:need], dtype=np.float64)
    except ValueError:
        raise _locate_bad_number(lines, i, path) from None
    if not np.all(np.abs(values) <= MAX_VALUE):          # also NaN
        raise _locate_bad_number(lines, i, path)
    end_sites = np.array([e if e is not None else np.full(3, np.nan) for e in h.end_sites]).reshape(-1, 3)
    return BvhMotion(
        names=tuple(h.names), parents=np.array(h.parents, dtype=np.int64),
        offsets=np.array(h.offsets, dtype=float).reshape(-1, 3), channels=tuple(h.channels),
        channel_start=np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64),
        end_sites=end_sites, frame_time=frame_time, values=values.reshape(n_frames, n_channels),
        path=Path(path) if path is not None else None)

