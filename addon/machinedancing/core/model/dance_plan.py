# SPDX-License-Identifier: GPL-3.0-or-later
"""The plan of a directed dance: the song's bars, how each bar is danced, the settings, the locks.

A :class:`DancePlan` is what a user directs (``directing``): redo, choose, lock, copy, mirror bars.
It holds

* the song it belongs to: the audio file's SHA-256, its duration and its beat grid (the times and
  bar positions of the beats, so that the plan dances the same bars again);
* the model it belongs to: the model file's SHA-256 (:func:`model_digest`);
* the settings of the dance: fps, seed, variation, beat accent, the key tolerances, IK legs, every
  frame, and the music direction (``song_plan.Direction``);
* per bar of the song (``generation.song_bars``): its number as the beat markers name it (Bar 1 =
  the first bar start at or after the song's time 0, ``BeatGrid.first_bar_from``), the
  ``bar_rendering.BarRendering`` (vocabulary, seed, draw, mirror, vary) and whether it is locked;
* the song's sections and repeat links (``music.song_structure``) when they were found;
* the history of redone ranges: the vocabulary sequences each range has had, so that redoing a
  range again steps on to the next alternative.

File: JSON, ``{"format": "machinedancing-plan", "version": 1, ...}``, written atomically;
:func:`read_plan` checks every field and raises :class:`PlanFileError` (one line) for a damaged
file; :meth:`DancePlan.check_song` and :meth:`DancePlan.check_model` for a plan of another song or
model.  Shapes: N bars.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from ..fileio import write_text_atomic
from .bar_rendering import BarRendering

__all__ = ["PLAN_FORMAT", "PLAN_VERSION", "PlanFileError", "DancePlan", "file_digest", "model_digest",
           "beats_digest", "read_plan", "write_plan"]

PLAN_FORMAT = "machinedancing-plan"
PLAN_VERSION = 1

_SETTINGS = {"fps": float, "seed": int, "variation": float, "beat_accent": float, "rotation_tolerance": float,
             "position_tolerance": float, "ik_legs": bool, "every_frame": bool, "follow_repeats": bool,
             "repeat_mode": str, "follow_energy": bool}
_BAR_FIELDS = ("bar", "vocab", "seed", "draw", "mirror", "vary", "lock")


class PlanFileError(UserInputError):
    """A plan file that is damaged, of another version, or made for another song or model."""


def file_digest(path) -> str:
    """The SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


_MODEL_DIGESTS: dict = {}


def model_digest(model) -> str:
    """The SHA-256 of the model's file (cached by path, size and modification time); for a model not
    read from a file, of its arrays."""
    path = getattr(model, "path", None)
    if path is not None and Path(path).is_file():
        st = Path(path).stat()
        key = (str(Path(path).resolve()), st.st_size, st.st_mtime_ns)
        if key not in _MODEL_DIGESTS:
            _MODEL_DIGESTS[key] = file_digest(path)
        return _MODEL_DIGESTS[key]
    h = hashlib.sha256()
    for name, value in sorted(model.to_arrays().items()):
        h.update(name.encode())
        h.update(np.ascontiguousarray(value).tobytes() if value.dtype.kind != "U" else str(value).encode())
    return h.hexdigest()


def beats_digest(grid) -> str:
    """The SHA-256 of a beat grid's times and positions (float64 bytes)."""
    h = hashlib.sha256()
    h.update(np.asarray(grid.times, dtype=np.float64).tobytes())
    h.update(np.asarray(grid.positions, dtype=np.float64).tobytes())
    return h.hexdigest()


@dataclass
class DancePlan:
    """A directed dance's plan (see the module doc).

    Attributes:
        song: {"audio_sha256", "duration", "beat_times", "beat_positions"}.
        model: {"sha256", "name"}.
        settings: the keys of ``_SETTINGS``.
        bars: (N,) int the song's bars (grid bar numbers, ``generation.song_bars``).
        first_bar: the grid bar that is Bar 1.
        rendering: the ``BarRendering`` of the N bars.
        locked: (N,) bool.
        sections: [(label, first, last)] in bar numbers (Bar 1 = 1), or [].
        repeat_of: (N,) int bar number each bar's music repeats (0: new music), or None.
        history: {"first-last": [[vocab of each bar of the range], ...]} the sequences a range had.
    """

    song: dict
    model: dict
    settings: dict
    bars: np.ndarray
    first_bar: int
    rendering: BarRendering
    locked: np.ndarray
    sections: list = field(default_factory=list)
    repeat_of: np.ndarray | None = None
    history: dict = field(default_factory=dict)

    # -- bars
    @property
    def num_bars(self) -> int:
        return int(self.bars.size)

    def numbers(self) -> np.ndarray:
        """(N,) each bar's number as the beat markers name it (Bar 1 = 1; bars before it ≤ 0)."""
        return self.bars - self.first_bar + 1

    def index_of(self, number: int) -> int:
        """The index of bar ``number`` (Bar 1 = 1) among the plan's bars; UserInputError outside."""
        i = int(number) + self.first_bar - 1 - int(self.bars[0])
        if not 0 <= i < self.num_bars:
            lo, hi = int(self.numbers()[0]), int(self.numbers()[-1])
            raise UserInputError(f"bar {number} is not in the song (its bars are {lo}–{hi})")
        return i

    def grid(self):
        from ..music.beats import BeatGrid

        return BeatGrid(np.asarray(self.song["beat_times"], dtype=float),
                        np.asarray(self.song["beat_positions"], dtype=float), source="the plan")

    def with_rendering(self, rendering: BarRendering, **changes) -> "DancePlan":
        return replace(self, rendering=rendering, **changes)

    # -- checks
    def check_song(self, audio_sha256: str, grid=None, *, where: str = "the plan") -> None:
        """PlanFileError unless the plan is for this audio (and, given, this beat grid)."""
        if self.song["audio_sha256"] != audio_sha256:
            raise PlanFileError(f"{where} was made for another song (its audio differs); use the plan of this "
                                f"song, or generate it anew with --plan-out")
        if grid is not None and beats_digest(grid) != beats_digest(self.grid()):
            raise PlanFileError(f"{where} was made on other beats of this song; leave out --beats/--bpm "
                                f"(the plan keeps its beats) or generate anew with --plan-out")

    def check_model(self, model, *, where: str = "the plan") -> None:
        """PlanFileError unless the plan is for ``model`` (its file's digest), and its vocabularies fit."""
        if self.model["sha256"] != model_digest(model):
            raise PlanFileError(f"{where} was made with another model ({self.model.get('name')}); pass that "
                                f"model with -m, or generate anew with --plan-out")
        if np.any(self.rendering.vocab >= model.n_vocab):
            raise PlanFileError(f"{where} names vocabularies the model does not have; the file is damaged")

    # -- file
    def to_json(self) -> dict:
        r = self.rendering
        rows = [[int(b), int(v), int(s), int(d), bool(m), bool(y), bool(k)] for b, v, s, d, m, y, k in
                zip(self.numbers(), r.vocab, r.seed, r.draw, r.mirror, r.vary, self.locked)]
        return {"format": PLAN_FORMAT, "version": PLAN_VERSION, "song": self.song, "model": self.model,
                "settings": self.settings, "first_bar": int(self.first_bar), "bar_fields": list(_BAR_FIELDS),
                "bars": rows, "sections": [list(s) for s in self.sections],
                "repeat_of": None if self.repeat_of is None else [int(x) for x in self.repeat_of],
                "history": self.history}


def write_plan(plan: DancePlan, path) -> None:
    """Write ``plan`` as JSON, atomically."""
    text = json.dumps(plan.to_json(), ensure_ascii=False, indent=1)
    write_text_atomic(path, text + "\n", suffix=".json")


def _fail(path, what: str):
    raise PlanFileError(f"{path}: not a usable MachineDancing plan ({what}); write one with "
                        f"generate SONG --plan-out PLAN.json")


def plan_from_json(data, path="the plan") -> DancePlan:
    """A :class:`DancePlan` from parsed JSON, every field checked (PlanFileError naming the first bad one)."""
    if not isinstance(data, dict) or data.get("format") != PLAN_FORMAT:
        _fail(path, "no machinedancing-plan format field")
    if data.get("version") != PLAN_VERSION:
        raise PlanFileError(f"{path}: a plan of version {data.get('version')!r}; this add-on reads version "
                            f"{PLAN_VERSION}: generate the song anew with --plan-out")
    try:
        song, model, settings = data["song"], data["model"], data["settings"]
        times = np.asarray(song["beat_times"], dtype=float)
        positions = np.asarray(song["beat_positions"], dtype=float)
        if not isinstance(song["audio_sha256"], str) or times.ndim != 1 or times.shape != positions.shape \
                or times.size < 2 or not np.all(np.diff(times) > 0) or not float(song["duration"]) > 0:
            _fail(path, "its song's beats")
        if not isinstance(model.get("sha256"), str):
            _fail(path, "its model")
        for name, kind in _SETTINGS.items():
            value = settings[name]
            if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
                continue
            if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
                _fail(path, f"setting {name}")
        if list(data["bar_fields"]) != list(_BAR_FIELDS):
            _fail(path, "its bar fields")
        rows = data["bars"]
        table = np.asarray(rows, dtype=np.int64)
        if table.ndim != 2 or table.shape[1] != len(_BAR_FIELDS) or table.shape[0] < 1:
            _fail(path, "its bars")
        first_bar = int(data["first_bar"])
        bars = table[:, 0] + first_bar - 1
        if np.any(np.diff(bars) != 1) or np.any(table[:, 1] < 0) or np.any(table[:, 3] < 0) \
                or np.any((table[:, 4:] != 0) & (table[:, 4:] != 1)):
            _fail(path, "its bars")
        rendering = BarRendering(vocab=table[:, 1].copy(), seed=table[:, 2].copy(), draw=table[:, 3].copy(),
                                 mirror=table[:, 4] == 1, vary=table[:, 5] == 1)
        sections = [(str(label), int(lo), int(hi)) for label, lo, hi in data.get("sections", [])]
        repeat_of = data.get("repeat_of")
        if repeat_of is not None:
            repeat_of = np.asarray(repeat_of, dtype=np.int64)
            if repeat_of.shape != bars.shape:
                _fail(path, "its repeat links")
        history = data.get("history", {})
        if not isinstance(history, dict):
            _fail(path, "its history")
        for key, seqs in history.items():
            lo, hi = (int(x) for x in str(key).split("-", 1))
            if any(len(seq) != hi - lo + 1 for seq in seqs):
                _fail(path, "its history")
    except PlanFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        _fail(path, f"{type(exc).__name__}: {exc}")
    return DancePlan(song=dict(song), model=dict(model), settings=dict(settings), bars=bars, first_bar=first_bar,
                     rendering=rendering, locked=table[:, 6] == 1, sections=sections, repeat_of=repeat_of,
                     history={str(k): [[int(v) for v in seq] for seq in seqs] for k, seqs in history.items()})


def read_plan(path) -> DancePlan:
    """Read and check a plan file (PlanFileError: one line, for a missing, damaged or other-version file)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PlanFileError(f"{path}: no such plan file; write one with generate SONG --plan-out PLAN.json") from None
    except (OSError, UnicodeDecodeError) as exc:
        _fail(path, f"cannot be read: {exc}")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        _fail(path, f"not JSON: {exc.msg} at line {exc.lineno}")
    return plan_from_json(data, path)
