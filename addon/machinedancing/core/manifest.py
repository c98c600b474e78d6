# SPDX-License-Identifier: GPL-3.0-or-later
"""Training manifests: which dances (and songs) a model is trained from.

A manifest is a TOML file::

    data_dir = "../../shared/data/mmd"    # relative to the manifest (default: its folder)
    mocap_dir = "../../shared/data/mocap/cmu_salsa"   # BVH files' folder, relative to the manifest
                                           # (default: data_dir)
    terms = "..."                          # the data's terms of use, copied into the model
    n_vocab = 20                           # optional: K, Kz and the seed to train with
    n_music = 5                            # (command-line options override them; default:
    seed = 0                               #  K and Kz chosen by BIC, seed 0)
    [[dance]]
    name = "wavefile"                      # optional (default: the VMD's stem)
    vmd = "wavefile_v2.vmd"                # relative to data_dir
    audio = "wavefile_short.mp3"           # relative to data_dir (optional)
    audio_offset_frames = 155.0            # VMD frame at which the song's time 0 plays
    beats_file = "wavefile_short.beats.txt"  # relative to the manifest; else beats are detected
    [[dance]]
    vmd = "galaxias_miku_v2.vmd"
    bpm = 150.0                            # no audio: a constant-tempo grid ...
    downbeat_frame = 12.0                  # ... with a bar starting at this VMD frame
    [[dance]]
    bvh = "60_03_scaled.bvh"               # a motion capture instead of a vmd, relative to mocap_dir
    map = "my_capture.map.toml"            # optional: a joint map (relative to the manifest) for
                                           # joint names the automatic matching does not know
    # any dance: start_frame / end_frame (VMD frames, 1/30 s; for a BVH from its first frame)
    # to use only part of it; a dance with neither audio nor bpm gets its grid estimated from
    # the motion. notes = "..." is free text.

``$MACHINEDANCING_SHARED_DATA`` (the folder holding the shared ``mmd/`` etc.)
overrides a data_dir (or mocap_dir) that goes through ``shared/data``: the part
after ``shared/data`` is then looked up under that variable instead.

A directory instead of a manifest: every ``*.vmd`` and ``*.bvh`` in it (sorted),
paired with an audio file of the same stem (.wav .mp3 .ogg .flac) when there is
one (offset 0, beats detected), else its grid estimated from the motion.

Every problem raises :class:`~.errors.TrainingDataError` naming the manifest,
the dance and the field.
"""
from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .errors import TrainingDataError

__all__ = ["AUDIO_SUFFIXES", "MOTION_SUFFIXES", "DanceSpec", "TrainingManifest", "load_training_set",
           "read_manifest", "scan_directory"]

AUDIO_SUFFIXES = (".wav", ".mp3", ".ogg", ".flac")
SHARED_DATA_ENV = "MACHINEDANCING_SHARED_DATA"

_DANCE_KEYS = {"name", "vmd", "bvh", "map", "audio", "audio_offset_frames", "beats_file", "bpm",
               "downbeat_frame", "start_frame", "end_frame", "notes"}
_TOP_KEYS = {"data_dir", "mocap_dir", "dance", "notes", "terms", "n_vocab", "n_music", "seed"}
MOTION_SUFFIXES = (".vmd", ".bvh")


@dataclass(frozen=True)
class DanceSpec:
    """One training dance and how to find its beats.

    Attributes:
        name: a label for messages and the training summary.
        vmd: the VMD motion file, or None for a motion capture.
        audio: the paired song, or None.
        audio_offset_frames: VMD frame (fractional) at which the song's time 0 plays.
        beats_file: a beats file in song seconds (with audio), or None to detect.
        bpm, downbeat_frame: a constant-tempo grid in the dance's own frames
            (dances without audio); None to estimate it from the motion.
        start_frame, end_frame: the part of the dance to use (VMD frames), or None.
        bvh: the BVH motion capture (instead of ``vmd``), or None.
        joint_map: a joint map file for the capture's names, or None.
    """

    name: str
    vmd: Path | None
    audio: Path | None = None
    audio_offset_frames: float = 0.0
    beats_file: Path | None = None
    bpm: float | None = None
    downbeat_frame: float | None = None
    start_frame: float | None = None
    end_frame: float | None = None
    bvh: Path | None = None
    joint_map: Path | None = None

    @property
    def motion_file(self) -> Path:
        """The dance's motion: its VMD or its BVH."""
        return self.vmd if self.vmd is not None else self.bvh

    @property
    def grid_source(self) -> str:
        """'beats file', 'detected from audio', 'bpm' or 'estimated from motion'."""
        if self.audio is not None:
            return "beats file" if self.beats_file is not None else "detected from audio"
        return "bpm" if self.bpm is not None else "estimated from motion"


@dataclass(frozen=True)
class TrainingManifest:
    """Attributes: ``source`` (the manifest file or directory), ``data_dir``, ``dances``,
    ``mocap_dir`` (where ``bvh`` files are found),
    ``terms`` (the training data's terms of use, or None when not stated), and the
    training settings ``n_vocab``, ``n_music``, ``seed`` (None when not stated)."""

    source: Path
    data_dir: Path
    dances: tuple[DanceSpec, ...]
    terms: str | None = None
    n_vocab: int | None = None
    n_music: int | None = None
    seed: int | None = None
    mocap_dir: Path | None = None


def _shared_override(data_dir_text: str, base: Path) -> Path:
    path = Path(data_dir_text)
    resolved = path if path.is_absolute() else base / path
    env = os.environ.get(SHARED_DATA_ENV)
    if env:
        parts = Path(os.path.normpath(resolved)).parts
        for i in range(len(parts) - 1):
            if parts[i] == "shared" and parts[i + 1] == "data":
                return Path(env).joinpath(*parts[i + 2:])
    return Path(os.path.normpath(resolved))


def _number(value, where: str, *, positive: bool = False, non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise TrainingDataError(f"{where} must be a finite number, got {value!r}")
    value = float(value)
    if positive and value <= 0:
        raise TrainingDataError(f"{where} must be positive, got {value}")
    if non_negative and value < 0:
        raise TrainingDataError(f"{where} must not be negative, got {value}")
    return value


def _existing_file(base: Path, value, where: str) -> Path:
    if not isinstance(value, str) or not value:
        raise TrainingDataError(f"{where} must be a file name (a string), got {value!r}")
    path = Path(value)
    path = path if path.is_absolute() else base / path
    if not path.is_file():
        raise TrainingDataError(f"{where}: file not found: {path}; fix the path or the data folder")
    return path


def read_manifest(path) -> TrainingManifest:
    """Read and check a TOML manifest (see the module docstring).

    Raises:
        TrainingDataError: unreadable TOML, an unknown or ill-typed field, a
            missing file, or no dance at all.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
        doc = tomllib.loads(text)
    except FileNotFoundError:
        raise TrainingDataError(f"{path}: training manifest not found") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TrainingDataError(f"{path}: not a readable TOML manifest ({exc}); "
                                f"see training/manifest.toml for the format") from None
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise TrainingDataError(f"{path}: unknown top-level field(s) {sorted(unknown)}; "
                                f"allowed: {sorted(_TOP_KEYS)}")
    base = path.resolve().parent
    data_dir_text = doc.get("data_dir", ".")
    if not isinstance(data_dir_text, str):
        raise TrainingDataError(f"{path}: data_dir must be a folder name (a string)")
    data_dir = _shared_override(data_dir_text, base)
    if not data_dir.is_dir():
        raise TrainingDataError(f"{path}: data folder not found: {data_dir} "
                                f"(set data_dir, or ${SHARED_DATA_ENV} to the shared data folder)")
    mocap_dir = data_dir
    if "mocap_dir" in doc:
        if not isinstance(doc["mocap_dir"], str):
            raise TrainingDataError(f"{path}: mocap_dir must be a folder name (a string)")
        mocap_dir = _shared_override(doc["mocap_dir"], base)
        if not mocap_dir.is_dir():
            raise TrainingDataError(f"{path}: motion capture folder not found: {mocap_dir} "
                                    f"(set mocap_dir, or ${SHARED_DATA_ENV} to the shared data folder)")
    entries = doc.get("dance", [])
    if not isinstance(entries, list) or not entries:
        raise TrainingDataError(f"{path}: no [[dance]] entries; add at least one dance with a vmd")
    dances = []
    names = set()
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise TrainingDataError(f"{path}: dance #{i + 1} is not a table")
        label = entry.get("name") or entry.get("vmd") or entry.get("bvh") or f"#{i + 1}"
        where = f"{path}: dance {label!s}"
        dances.append(_parse_dance(entry, where, data_dir, base, mocap_dir))
        if dances[-1].name in names:
            raise TrainingDataError(f"{where}: the name {dances[-1].name!r} is used twice")
        names.add(dances[-1].name)
    terms = doc.get("terms")
    if terms is not None and (not isinstance(terms, str) or not terms.strip()):
        raise TrainingDataError(f"{path}: terms must be text (the training data's terms of use)")
    settings = {}
    for key in ("n_vocab", "n_music", "seed"):
        if key in doc:
            value = doc[key]
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "seed" else 1):
                raise TrainingDataError(f"{path}: {key} must be a whole number"
                                        f"{' >= 0' if key == 'seed' else ' >= 1'}, got {value!r}")
            settings[key] = int(value)
    return TrainingManifest(source=path, data_dir=data_dir, dances=tuple(dances),
                            terms=" ".join(terms.split()) if terms else None, mocap_dir=mocap_dir, **settings)


def _parse_dance(entry: dict, where: str, data_dir: Path, base: Path, mocap_dir: Path) -> DanceSpec:
    unknown = set(entry) - _DANCE_KEYS
    if unknown:
        raise TrainingDataError(f"{where}: unknown field(s) {sorted(unknown)}; allowed: {sorted(_DANCE_KEYS)}")
    if ("vmd" in entry) == ("bvh" in entry):
        raise TrainingDataError(f"{where}: give the motion as either vmd = \"dance.vmd\" or bvh = \"capture.bvh\""
                                + (" (not both)" if "vmd" in entry else " (the motion file is missing)"))
    vmd = _existing_file(data_dir, entry["vmd"], f"{where}, vmd") if "vmd" in entry else None
    bvh = _existing_file(mocap_dir, entry["bvh"], f"{where}, bvh") if "bvh" in entry else None
    if "map" in entry and bvh is None:
        raise TrainingDataError(f"{where}: map (a joint map) is for a bvh dance")
    joint_map = _existing_file(base, entry["map"], f"{where}, map") if "map" in entry else None
    name = entry.get("name", (vmd or bvh).stem)
    if not isinstance(name, str) or not name:
        raise TrainingDataError(f"{where}: name must be a non-empty string")
    audio = _existing_file(data_dir, entry["audio"], f"{where}, audio") if "audio" in entry else None
    offset = _number(entry.get("audio_offset_frames", 0.0), f"{where}, audio_offset_frames")
    beats_file = None
    if "beats_file" in entry:
        if audio is None:
            raise TrainingDataError(f"{where}: beats_file needs audio (its times are song seconds); "
                                    f"for a dance without audio give bpm and downbeat_frame")
        beats_file = _existing_file(base, entry["beats_file"], f"{where}, beats_file")
    if "audio_offset_frames" in entry and audio is None:
        raise TrainingDataError(f"{where}: audio_offset_frames is given but there is no audio")
    bpm = downbeat = None
    if "bpm" in entry or "downbeat_frame" in entry:
        if audio is not None:
            raise TrainingDataError(f"{where}: bpm/downbeat_frame are for dances without audio; "
                                    f"with audio give a beats_file (or let beats be detected)")
        if "bpm" not in entry or "downbeat_frame" not in entry:
            raise TrainingDataError(f"{where}: give both bpm and downbeat_frame (or neither, "
                                    f"to estimate the grid from the motion)")
        bpm = _number(entry["bpm"], f"{where}, bpm", positive=True)
        if not 30.0 <= bpm <= 400.0:
            raise TrainingDataError(f"{where}: bpm {bpm} is outside 30–400")
        downbeat = _number(entry["downbeat_frame"], f"{where}, downbeat_frame")
    start = end = None
    if "start_frame" in entry:
        start = _number(entry["start_frame"], f"{where}, start_frame", non_negative=True)
    if "end_frame" in entry:
        end = _number(entry["end_frame"], f"{where}, end_frame", positive=True)
    if start is not None and end is not None and end <= start:
        raise TrainingDataError(f"{where}: end_frame ({end}) must come after start_frame ({start})")
    if "notes" in entry and not isinstance(entry["notes"], str):
        raise TrainingDataError(f"{where}: notes must be text")
    return DanceSpec(name=name, vmd=vmd, audio=audio, audio_offset_frames=offset, beats_file=beats_file,
                     bpm=bpm, downbeat_frame=downbeat, start_frame=start, end_frame=end, bvh=bvh,
                     joint_map=joint_map)


def scan_directory(directory) -> TrainingManifest:
    """Every VMD and BVH in a folder, paired with a same-stem audio file when there is one.

    Raises:
        TrainingDataError: the folder holds no ``.vmd`` or ``.bvh`` file.
    """
    directory = Path(directory)
    vmds = sorted(p for p in directory.iterdir() if p.is_file() and p.suffix.lower() in MOTION_SUFFIXES)
    if not vmds:
        raise TrainingDataError(f"{directory}: no .vmd or .bvh motion in this folder; put VMD dances or BVH "
                                f"captures (and same-named songs) there, or give a manifest")
    dances = []
    for vmd in vmds:
        audio = None
        for suffix in AUDIO_SUFFIXES:
            for candidate in (vmd.with_suffix(suffix), vmd.with_suffix(suffix.upper())):
                if candidate.is_file():
                    audio = candidate
                    break
            if audio is not None:
                break
        is_bvh = vmd.suffix.lower() == ".bvh"
        dances.append(DanceSpec(name=vmd.stem, vmd=None if is_bvh else vmd, bvh=vmd if is_bvh else None,
                                audio=audio))
    return TrainingManifest(source=directory, data_dir=directory, dances=tuple(dances), mocap_dir=directory)


def load_training_set(manifest_or_dir) -> TrainingManifest:
    """A manifest file or a folder of dances (see the module docstring)."""
    path = Path(manifest_or_dir)
    if path.is_dir():
        return scan_directory(path)
    if not path.exists():
        raise TrainingDataError(f"{path}: no such manifest or folder")
    return read_manifest(path)
