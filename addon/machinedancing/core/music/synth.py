# SPDX-License-Identifier: GPL-3.0-or-later
"""Synthesised songs with known beats and timbres, for tests, the demo and Blender tests.

:func:`synthesize_song` renders a 4/4 song at a constant tempo: a kick drum on
every beat (twice as loud on bar starts, with a short noise crash there), plus,
per bar, one of the :data:`TIMBRES` playing notes that change every bar.  The
timbres are far apart in MFCC space (tests check it):

=====  ==============  ====================================================
id     name            what it is
=====  ==============  ====================================================
0      sine_bass       low sine bass (55-120 Hz), one note per beat
1      saw_lead        bright band-limited sawtooth lead (440-880 Hz), eighths
2      noise_hats      high-passed noise hi-hats on sixteenths
3      fm_bell         FM bell chords (1.2-2.4 kHz carriers), two per bar
4      square_organ    mid square-wave organ chord held through the bar
=====  ==============  ====================================================

Options for testing beat trackers: ``bpm`` may be one tempo per bar (a tempo
change), ``offbeat_accents`` adds a loud bright chord stab on every off-beat
(the "and" between two beats: a syncopated, reggae-like accent that is louder
than the kick), ``kick_on_beats=False`` leaves the kick out (only the timbres
and the accents mark the time), and ``beats_per_bar`` may give a bar two or
three beats (a 2/4 or 3/4 bar: the first beats of a normal bar).

**Stress songs** (:func:`synthesize_rock_song`, :data:`STRESS_SONGS`): what makes
a tracker lock half a beat off in rock and metal.  Distorted power-chord guitar
and bass play palm-muted eighth-note chugs of equal weight on and off the beat;
a kick on beats 1 and 3, a snare on 2 and 4; optionally closed hi-hats on every
off-beat and syncopated accents: the next bar's chord pushed onto the "and" of
4 (a crash with it, the bar line's chug tied over), and a stab on the "and" of 2.

Everything is deterministic given ``seed``.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .beats import BEATS_PER_BAR, BeatGrid

TIMBRES = ("sine_bass", "saw_lead", "noise_hats", "fm_bell", "square_organ")


def _expand_sections(bars: int, sections) -> np.ndarray:
    """(bars,) timbre id of every bar from per-bar ids, equal sections, or (id, n_bars) pairs."""
    sections = list(sections)
    if not sections:
        raise ValueError("sections must name at least one timbre")
    if all(isinstance(s, (tuple, list)) for s in sections):
        ids = np.concatenate([np.full(int(n), int(t)) for t, n in sections])
        if len(ids) != bars:
            raise ValueError(f"sections cover {len(ids)} bars, not {bars}")
    elif len(sections) == bars:
        ids = np.asarray(sections, dtype=int)
    elif bars % len(sections) == 0:
        ids = np.repeat(np.asarray(sections, dtype=int), bars // len(sections))
    else:
        raise ValueError(f"{len(sections)} sections do not divide {bars} bars evenly; "
                         "give one timbre per bar or (timbre, n_bars) pairs")
    if ids.min() < 0 or ids.max() >= len(TIMBRES):
        raise ValueError(f"timbre ids must be 0..{len(TIMBRES) - 1}")
    return ids


def _env(n: int, sr: int, attack: float, decay: float) -> np.ndarray:
    t = np.arange(n) / sr
    return np.minimum(1.0, t / max(attack, 1e-4)) * np.exp(-t / decay)


def _kick(sr: int) -> np.ndarray:
    n = int(0.18 * sr)
    t = np.arange(n) / sr
    freq = 50.0 + 110.0 * np.exp(-t / 0.03)
    phase = 2 * np.pi * np.cumsum(freq) / sr
    return np.sin(phase) * _env(n, sr, 0.002, 0.06)


_TABLE_SIZE = 4096


@functools.lru_cache(maxsize=64)
def _wavetable(top_harmonic: int, odd_only: bool) -> np.ndarray:
    """(TABLE_SIZE + 1,) one period of Σ sin(2π k x) / k, k = 1..top_harmonic (odd k only)."""
    harmonics = np.arange(1, top_harmonic + 1, 2 if odd_only else 1)
    x = np.arange(_TABLE_SIZE) / _TABLE_SIZE
    table = (np.sin(2 * np.pi * np.outer(harmonics, x)) / harmonics[:, None]).sum(axis=0)
    table = np.append(table, table[0])
    table.setflags(write=False)
    return table


def _bandlimited(f: float, n: int, sr: int, *, odd_only: bool = False) -> np.ndarray:
    """(n,) band-limited sawtooth (or square with ``odd_only``) at ``f`` Hz: Σ sin(2π k f t) / k
    over harmonics below sr/2 - 500 Hz, read from a one-period wavetable (linear interpolation)."""
    table = _wavetable(int((sr / 2 - 500) // f), odd_only)
    phase = (f * np.arange(n) / sr) % 1.0 * _TABLE_SIZE
    i = phase.astype(int)
    u = phase - i
    return table[i] * (1 - u) + table[i + 1] * u


def _hp_noise(rng, n: int) -> np.ndarray:
    x = rng.standard_normal(n + 2)
    return (x[2:] - 2 * x[1:-1] + x[:-2]) / 4.0  # second difference: a high-pass


def _add(out: np.ndarray, start: int, sig: np.ndarray) -> None:
    if start >= len(out):
        return
    end = min(len(out), start + len(sig))
    out[start:end] += sig[:end - start]


def _render_bar(timbre: int, out: np.ndarray, start: int, beat_samples: int, sr: int, rng) -> None:
    bar_samples = BEATS_PER_BAR * beat_samples
    if timbre == 0:  # sine bass: one note per beat, root changes per bar
        root = 55.0 * 2 ** (rng.integers(0, 7) / 12)
        for b in range(BEATS_PER_BAR):
            f = root * (1.5 if b == 2 else 1.0)
            n = int(beat_samples * 0.95)
            t = np.arange(n) / sr
            sig = (np.sin(2 * np.pi * f * t) + 0.2 * np.sin(4 * np.pi * f * t)) * _env(n, sr, 0.01, 0.25)
            _add(out, start + b * beat_samples, 0.7 * sig)
    elif timbre == 1:  # saw lead: eighth notes from a scale, band-limited
        scale = 440.0 * 2 ** (np.array([0, 2, 4, 7, 9, 12]) / 12)
        step = beat_samples // 2
        for k in range(2 * BEATS_PER_BAR):
            f = scale[rng.integers(0, len(scale))]
            n = int(step * 0.9)
            sig = _bandlimited(f, n, sr)
            _add(out, start + k * step, 0.25 * sig * _env(n, sr, 0.005, 0.12))
    elif timbre == 2:  # noise hats on sixteenths, accented eighths
        step = beat_samples // 4
        for k in range(4 * BEATS_PER_BAR):
            n = int(0.05 * sr)
            gain = 0.6 if k % 2 == 0 else 0.35
            _add(out, start + k * step, gain * _hp_noise(rng, n) * _env(n, sr, 0.001, 0.015))
        n = bar_samples
        _add(out, start, 0.05 * _hp_noise(rng, n))
    elif timbre == 3:  # FM bell chords, two per bar
        for half in range(2):
            base = 1200.0 * 2 ** (rng.integers(0, 5) / 12)
            n = 2 * beat_samples
            t = np.arange(n) / sr
            sig = np.zeros(n)
            for ratio in (1.0, 1.26, 1.5):
                fc = base * ratio
                sig += np.sin(2 * np.pi * fc * t + 2.5 * np.exp(-t / 0.3) * np.sin(2 * np.pi * 1.4 * fc * t))
            _add(out, start + half * n, 0.2 * sig * _env(n, sr, 0.002, 0.35))
    elif timbre == 4:  # square organ chord held through the bar
        root = 220.0 * 2 ** (rng.integers(0, 5) / 12)
        n = int(bar_samples * 0.97)
        t = np.arange(n) / sr
        sig = np.zeros(n)
        for ratio in (1.0, 1.26, 1.5):
            sig += _bandlimited(root * ratio, n, sr, odd_only=True)
        _add(out, start, 0.12 * sig * np.minimum(1.0, t / 0.02) * np.minimum(1.0, (n - np.arange(n)) / (0.02 * sr)))


def _stab(sr: int, rng, n: int) -> np.ndarray:
    """A short bright chord (three band-limited sawtooths around 1 kHz) with a noise click."""
    t = np.arange(n) / sr
    base = 660.0 * 2 ** (rng.integers(0, 5) / 12)
    sig = sum(_bandlimited(base * r, n, sr) for r in (1.0, 1.26, 1.5)) / 3.0
    sig = sig + 0.5 * _hp_noise(rng, n)
    return sig * _env(n, sr, 0.001, 0.05) * (t < 0.15)


def synthesize_song(*, bpm, bars: int, sections, sr: int = 22050, seed: int = 0,
                    lead_in: float = 0.5, tail: float = 1.0, offbeat_accents: float = 0.0,
                    kick_on_beats: bool = True, beats_per_bar=BEATS_PER_BAR) -> tuple[np.ndarray, int, BeatGrid]:
    """Render a beat-driven 4/4 song with known bars and timbres.

    Args:
        bpm: tempo in beats per minute, or a sequence of one tempo per bar.
        bars: number of bars.
        sections: timbre ids (indices into :data:`TIMBRES`): one per bar, one per equal
            section (its length must divide ``bars``), or (timbre id, n_bars) pairs.
        sr: sample rate.
        seed: random seed of the notes and noise (same seed, same song).
        lead_in: seconds of silence before the first bar.
        tail: seconds after the last bar (the kick of the closing bar line rings there).
        offbeat_accents: gain of a chord stab on every off-beat (0: none; 1.0: louder than the kick).
        kick_on_beats: whether the kick drum plays (on every beat, accented on bar starts).
        beats_per_bar: 4, or one number of beats (2, 3 or 4) per bar.

    Returns:
        y (n,) float32 peaking at 0.9, sr, and the true BeatGrid (bar 0 starts at ``lead_in``;
        beats up to the bar line closing the last bar).
    """
    tempi = np.broadcast_to(np.asarray(bpm, dtype=float), (bars,)) if np.ndim(bpm) == 0 else np.asarray(bpm, float)
    if bars < 1 or len(tempi) != bars or not np.all(tempi > 0):
        raise ValueError("bpm must be positive (one tempo, or one per bar) and bars at least 1")
    counts = np.broadcast_to(np.asarray(beats_per_bar, dtype=int), (bars,)) if np.ndim(beats_per_bar) == 0 \
        else np.asarray(beats_per_bar, dtype=int)
    if len(counts) != bars or counts.min() < 2 or counts.max() > BEATS_PER_BAR:
        raise ValueError(f"beats_per_bar must be 2..{BEATS_PER_BAR}, one number or one per bar")
    ids = _expand_sections(bars, sections)
    rng = np.random.default_rng(seed)
    beat_samples = np.round(60.0 / tempi * sr).astype(int)          # (bars,): the grid matches the samples
    first = int(round(lead_in * sr))
    bar_starts = first + np.concatenate([[0], np.cumsum(counts * beat_samples)])
    total = int(bar_starts[-1]) + int(tail * sr)
    out = np.zeros(total)
    kick = _kick(sr)
    crash_n = int(0.25 * sr)
    stab_n = int(0.2 * sr)
    for bar in range(bars + 1):
        bar_start = int(bar_starts[bar])
        step = int(beat_samples[min(bar, bars - 1)])
        n_beats = int(counts[bar]) if bar < bars else 1
        if kick_on_beats:
            for b in range(n_beats):
                _add(out, bar_start + b * step, (1.0 if b == 0 else 0.5) * kick)
        _add(out, bar_start, 0.15 * _hp_noise(rng, crash_n) * _env(crash_n, sr, 0.001, 0.08))
        if bar < bars:
            if n_beats == BEATS_PER_BAR:
                _render_bar(int(ids[bar]), out, bar_start, step, sr, rng)
            else:                                   # a short bar: the first beats of a whole one
                whole = np.zeros(BEATS_PER_BAR * step + sr)
                _render_bar(int(ids[bar]), whole, 0, step, sr, rng)
                _add(out, bar_start, whole[:n_beats * step])
            if offbeat_accents > 0:
                for b in range(n_beats):
                    _add(out, bar_start + b * step + step // 2, offbeat_accents * _stab(sr, rng, stab_n))
    out *= 0.9 / max(1e-9, np.max(np.abs(out)))
    times = np.concatenate([bar_starts[bar] + np.arange(counts[bar]) * beat_samples[bar] for bar in range(bars)]
                           + [[bar_starts[-1]]]) / sr
    positions = np.concatenate([bar + np.arange(counts[bar]) / counts[bar] for bar in range(bars)] + [[bars]])
    grid = BeatGrid(times, positions, source="synthesised song")
    return out.astype(np.float32), sr, grid


# ----------------------------------------------------------------------------- stress songs (rock / metal)

#: Roots of the riff's chords (E2, G2, A2, C3, D3 in Hz), one per bar.
_RIFF_ROOTS = 82.41 * 2 ** (np.array([0, 3, 5, 8, 10]) / 12)


def _chug(root: float, n: int, sr: int, drive: float) -> np.ndarray:
    """A palm-muted power chord (root, fifth, octave; band-limited saws through tanh), n samples."""
    sig = sum(_bandlimited(root * r, n, sr) for r in (1.0, 1.5, 2.0))
    return np.tanh(drive * sig) * _env(n, sr, 0.002, 0.07)


def _bass(root: float, n: int, sr: int) -> np.ndarray:
    """A picked bass note an octave below ``root`` (a saw, one-pole low-passed at ~300 Hz)."""
    from scipy.signal import lfilter

    a = np.exp(-2 * np.pi * 300.0 / sr)
    return lfilter([1 - a], [1, -a], _bandlimited(root / 2, n, sr)) * _env(n, sr, 0.003, 0.12)


def _rock_kick(sr: int, rng) -> np.ndarray:
    """The kick with a beater click (a 5 ms noise burst), as metal mixes have it."""
    click_n = int(0.005 * sr)
    out = _kick(sr)
    out[:click_n] += 0.4 * _hp_noise(rng, click_n) * _env(click_n, sr, 0.0005, 0.002)
    return out


def _snare(sr: int, rng) -> np.ndarray:
    n = int(0.2 * sr)
    t = np.arange(n) / sr
    body = np.sin(2 * np.pi * 185.0 * t) * _env(n, sr, 0.001, 0.05)
    return 0.5 * body + 0.5 * rng.standard_normal(n) * _env(n, sr, 0.001, 0.07)


def _hat(sr: int, rng) -> np.ndarray:
    n = int(0.06 * sr)
    return _hp_noise(rng, n) * _env(n, sr, 0.001, 0.02)


@dataclass(frozen=True)
class RockParts:
    """Gains of a stress song's parts (0 leaves a part out).

    Attributes:
        guitar, bass: eighth-note chugs, equal on and off the beat.
        kick: beats 1 and 3.  snare: beats 2 and 4.
        hats: closed hi-hats on every off-beat.
        push: the next bar's chord (long, with a crash) on the "and" of 4, the bar line's chug tied over,
            at the end of every ``push_every``-th bar.
        stab: an accented chord on the "and" of 2.
    """

    guitar: float = 0.4
    bass: float = 0.3
    kick: float = 1.0
    snare: float = 1.0
    hats: float = 0.0
    push: float = 0.0
    stab: float = 0.0
    push_every: int = 1


def synthesize_rock_song(*, bpm: float, bars: int, parts: RockParts = RockParts(), sr: int = 22050, seed: int = 0,
                         lead_in: float = 0.5, tail: float = 1.0, drive: float = 4.0,
                         without_drums: tuple[int, int] | None = None) -> tuple[np.ndarray, int, BeatGrid]:
    """Render a 4/4 rock song of eighth-note chugs (see the module doc) with known beats and bars.

    Args:
        bpm: the constant tempo.  bars: number of bars.  parts: the gains of its parts.
        drive: the guitar's distortion (tanh gain).
        without_drums: bars [first, end) with no kick, snare or hi-hat: the chugs alone, alike on and
            off the beat (a stretch whose phase nothing in it decides).

    Returns:
        y (n,) float32 peaking at 0.9, sr, and the true BeatGrid (bar 0 starts at ``lead_in``).
    """
    if bars < 1 or not bpm > 0:
        raise ValueError("bpm must be positive and bars at least 1")
    rng = np.random.default_rng(seed)
    beat = int(round(60.0 / bpm * sr))
    eighth = beat // 2
    first = int(round(lead_in * sr))
    out = np.zeros(first + (bars * BEATS_PER_BAR + 1) * beat + int(tail * sr))
    roots = _RIFF_ROOTS[rng.permutation(np.resize(np.arange(len(_RIFF_ROOTS)), bars)) % len(_RIFF_ROOTS)]
    kick, snare = _rock_kick(sr, rng), _snare(sr, rng)
    chug_n = int(0.9 * eighth)
    was_pushed = False
    for bar in range(bars):
        start = first + bar * BEATS_PER_BAR * beat
        root = roots[bar]
        following = roots[bar + 1] if bar + 1 < bars else root
        pushed = parts.push > 0 and bar + 1 < bars and (bar + 1) % parts.push_every == 0
        silent = without_drums is not None and without_drums[0] <= bar < without_drums[1]
        for k in range(2 * BEATS_PER_BAR):
            at = start + k * eighth
            tied = was_pushed and k == 0                          # held over from the push
            if k == 7 and pushed:
                long_n = 3 * eighth
                _add(out, at, parts.push * parts.guitar * np.tanh(drive * sum(
                    _bandlimited(following * r, long_n, sr) for r in (1.0, 1.5, 2.0))) * _env(long_n, sr, 0.002, 0.25))
                _add(out, at, parts.push * parts.bass * _bass(following, long_n, sr))
                crash_n = int(0.6 * sr)
                _add(out, at, 0.5 * parts.push * _hp_noise(rng, crash_n) * _env(crash_n, sr, 0.001, 0.3))
            elif not tied:
                gain = 1.0 + (parts.stab if k == 3 else 0.0)
                _add(out, at, gain * parts.guitar * _chug(root, chug_n, sr, drive))
                _add(out, at, gain * parts.bass * _bass(root, chug_n, sr))
            if parts.hats > 0 and k % 2 == 1 and not silent:
                _add(out, at, parts.hats * _hat(sr, rng))
        was_pushed = pushed
        for b in range(BEATS_PER_BAR if not silent else 0):
            at = start + b * beat
            if b % 2 == 0 and parts.kick > 0:
                _add(out, at, parts.kick * kick)
            if b % 2 == 1 and parts.snare > 0:
                _add(out, at, parts.snare * snare)
    out *= 0.9 / max(1e-9, np.max(np.abs(out)))
    times = (first + np.arange(bars * BEATS_PER_BAR + 1) * beat) / sr
    grid = BeatGrid(times, np.arange(bars * BEATS_PER_BAR + 1) / BEATS_PER_BAR, source="synthesised rock song")
    return out.astype(np.float32), sr, grid


#: The stress songs of the tests and of ``evaluate-beats``: name -> (tempo in BPM, parts).  Each has
#: eighth-note chugs of guitar and bass, a kick on 1 and 3 and a snare on 2 and 4; they differ in the
#: off-beat hi-hats, the syncopated accents and how far the drums stand out of the guitars.
STRESS_SONGS = {
    "chugs_140": (140.0, RockParts()),
    "offbeat_hats_150": (150.0, RockParts(hats=1.0)),
    "pushes_140": (140.0, RockParts(hats=0.5, push=1.0)),
    "push_stabs_150": (150.0, RockParts(hats=0.5, push=1.0, stab=0.5)),
    "quiet_drums_pushes_140": (140.0, RockParts(kick=0.4, snare=0.4, hats=0.4, push=1.0)),
    "buried_drums_150": (150.0, RockParts(kick=0.35, snare=0.35, hats=0.6)),
    "buried_drums_pushes_140": (140.0, RockParts(kick=0.4, snare=0.4, hats=0.4, push=1.0, push_every=2)),
    "buried_drums_stabs_150": (150.0, RockParts(kick=0.35, snare=0.35, hats=0.6, stab=1.0)),
    "pushes_120": (120.0, RockParts(hats=0.5, push=1.0)),
    "syncopated_95": (95.0, RockParts(hats=0.5, push=1.0, stab=0.5)),
}
#: Bars of every stress song.
STRESS_BARS = 48


def stress_song(name: str, *, seed: int = 1, bars: int = STRESS_BARS) -> tuple[np.ndarray, int, BeatGrid]:
    """The stress song ``name`` of :data:`STRESS_SONGS` (``synthesize_rock_song``)."""
    bpm, parts = STRESS_SONGS[name]
    return synthesize_rock_song(bpm=bpm, bars=bars, parts=parts, seed=seed)


def bar_timbres(bars: int, sections) -> np.ndarray:
    """(bars,) the timbre id of each bar, as :func:`synthesize_song` lays ``sections`` out."""
    return _expand_sections(bars, sections)
