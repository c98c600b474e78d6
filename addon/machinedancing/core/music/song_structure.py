# SPDX-License-Identifier: GPL-3.0-or-later
"""A song's structure bar by bar: which bars repeat earlier music, its sections, how intense each bar is.

From the per-bar descriptors of :mod:`.bar_features` (N bars, ``music_distance`` between bars,
about 2 for two typical bars of a song, near 0 for a repeat):

* **Context distance** (:func:`context_distance`): bars n and m are compared with their
  surroundings: the smallest block distance (4-bar blocks, aligned bar for bar) over the blocks
  that hold n at the same place as m.  A bar repeats another when some phrase around it
  repeats; one bar alike by chance does not count.
* **Repeats** (:func:`find_repeats`): the song's most similar pairs of 4-bar blocks (the
  :data:`REPEAT_SHARE` closest at lags of at least :data:`MIN_REPEAT_LAG` bars, under
  :data:`REPEAT_DISTANCE`, every aligned bar under :data:`MAX_BAR_DISTANCE`), most similar first,
  join their aligned bars into one *music* (union–find), unless the two musics are on average no
  nearer than :data:`LINKAGE_DISTANCE`, their intensities differ by more than
  :data:`REPEAT_INTENSITY_GAP`, two of their bars would be closer than :data:`MIN_LOOP_BARS` or
  the music would recur more than :data:`MAX_OCCURRENCES` times.  A bar of a music after its first
  repeats the first; bars that repeat nothing are *new* music.
* **Sections** (:func:`section_boundaries`): boundaries where a repeated passage starts or ends,
  and at the peaks of a checkerboard novelty (Foote) of half-width :data:`NOVELTY_HALF_BARS` on the
  bar distance, at least :data:`MIN_SECTION_BARS` apart; each section is labelled by the earlier section it repeats
  (:func:`aligned_distance`: the mean context distance of its bars to that section's, aligned bar for
  bar at the best offset): under
  :data:`SAME_SECTION_DISTANCE` the same letter, under :data:`VARIANT_SECTION_DISTANCE` the same
  letter primed (A′), else the next new letter.
* **Intensity** (:func:`intensity_level`, :func:`bar_intensity`): loudness, spectral flux and
  onsets per beat about the song's median bar, in natural units (6 dB, a doubling of flux, one
  onset a beat), averaged, smoothed over :data:`INTENSITY_SMOOTH_BARS` bars and turned into
  quantiles within the song (0 the calmest bar, 1 the most intense), the distribution blurred by
  :data:`INTENSITY_BANDWIDTH` units: a quiet verse is low and the loudest chorus high whatever the
  song's overall level, while a song of even level (constant music) stays near 0.5.

Bars less than half inside the song take no part: they repeat nothing, join the neighbouring
section and have intensity 0.
"""
from __future__ import annotations

import string
from dataclasses import dataclass

import numpy as np

from .bar_features import BarMusic, block_distance, music_distance

#: Bars of a block, the unit of a repeated phrase (and of issue 20's measure).
BLOCK_BARS = 4
#: Repeats are at least this many bars apart (blocks that do not overlap).
MIN_REPEAT_LAG = 4
#: The share of the song's block pairs that may be repeats (the measure's repeat pairs: 5 %) ...
REPEAT_SHARE = 0.05
#: ... and only under this music distance (about 2 for two typical bars): a song without repeats has none.
REPEAT_DISTANCE = 1.4
#: Every bar of a repeated block under this distance to its partner.
MAX_BAR_DISTANCE = 1.8
#: Two musics join only when their bars are on average nearer than this (no chaining through a song).
LINKAGE_DISTANCE = 1.8
#: ... and their mean intensities (quantiles) differ by at most this (a quiet and a loud take differ).
REPEAT_INTENSITY_GAP = 0.3
#: The shortest loop, in bars: an eight-count.
MIN_LOOP_BARS = 2
#: A music recurs at most this many times (no loop over a whole song).
MAX_OCCURRENCES = 8
NOVELTY_HALF_BARS = 4
MIN_SECTION_BARS = 4
SAME_SECTION_DISTANCE = 0.9
VARIANT_SECTION_DISTANCE = 1.3
INTENSITY_SMOOTH_BARS = 3
#: The blur of the intensity's distribution, in its natural units.
INTENSITY_BANDWIDTH = 0.25
LOUDNESS_UNIT_DB = 6.0


@dataclass(frozen=True)
class Section:
    """Bars ``start`` .. ``stop - 1`` (indices into the song's bars) and their label (``A``, ``B``, ``A′``)."""

    start: int
    stop: int
    label: str

    @property
    def letter(self) -> str:
        """The label without its primes: sections of one letter are the same music."""
        return self.label.rstrip("′")


@dataclass(frozen=True)
class SongStructure:
    """Bar-level structure of a song (see the module doc).

    Attributes:
        bars: (N,) the song's bar numbers.
        repeat_of: (N,) int the index of the earlier bar each bar repeats, −1 for new music.
        sections: the sections, in order, covering every bar.
        intensity: (N,) float in [0, 1], quantiles within the song.
        context: (N, N) context distance of every two bars (inf where not comparable).
    """

    bars: np.ndarray
    repeat_of: np.ndarray
    sections: tuple
    intensity: np.ndarray
    context: np.ndarray

    def __len__(self) -> int:
        return int(self.bars.size)

    def section_ranges(self, first_bar: int | None = None) -> list[tuple[str, int, int]]:
        """(label, first, last) of each section in bar numbers as the beat markers name them: the
        grid's bar ``first_bar`` is bar 1 (default: the song's first bar, ``bars[0]``); bars before
        it count as bar 1."""
        first_bar = int(self.bars[0]) if first_bar is None else int(first_bar)
        out = []
        for s in self.sections:
            lo = max(1, int(self.bars[s.start]) - first_bar + 1)
            hi = max(1, int(self.bars[s.stop - 1]) - first_bar + 1)
            out.append((s.label, lo, hi))
        return out

    def describe(self, first_bar: int | None = None) -> str:
        """One line: the sections as ``A 1–8 · B 9–16 · A′ 17–24`` (:meth:`section_ranges`)."""
        return " · ".join(f"{label} {lo}–{hi}" for label, lo, hi in self.section_ranges(first_bar))


def context_distance(bar_distance: np.ndarray, block: int = BLOCK_BARS) -> np.ndarray:
    """(N, N) the smallest block distance over the aligned blocks that hold bars n and m at the same
    place (see the module doc); inf for pairs no block holds (songs shorter than a block)."""
    d = np.asarray(bar_distance, dtype=float)
    n = d.shape[0]
    blocks = block_distance(d, block)                        # (n - block + 1,)²
    nb = blocks.shape[0]
    out = np.full((n, n), np.inf)
    for k in range(block):                                   # bar n is place k of the block starting n - k
        out[k:k + nb, k:k + nb] = np.minimum(out[k:k + nb, k:k + nb], blocks)
    return out


def find_repeats(blocks: np.ndarray, context: np.ndarray, *, block: int = BLOCK_BARS,
                 min_lag: int = MIN_REPEAT_LAG, share: float = REPEAT_SHARE, cap: float = REPEAT_DISTANCE,
                 min_gap: int = MIN_LOOP_BARS, linkage: float = LINKAGE_DISTANCE,
                 intensity: np.ndarray | None = None, intensity_gap: float = REPEAT_INTENSITY_GAP,
                 max_occurrences: int = MAX_OCCURRENCES, bar_distance: np.ndarray | None = None,
                 max_bar_distance: float = MAX_BAR_DISTANCE) -> np.ndarray:
    """(N,) int the first occurrence of the music each bar repeats (−1: none); see the module doc.

    Repeated passages are the most similar pairs of blocks: at lags of at least ``min_lag`` bars,
    the ``share`` of block pairs of the song with the smallest distance, and only those under
    ``cap`` whose every aligned bar is under ``max_bar_distance`` (``bar_distance``).  Taken most
    similar first, each pair makes its aligned bars one music (union–find), unless the music would
    then recur more than ``max_occurrences`` times, hold two bars closer than ``min_gap`` (a
    one-bar riff is danced as a phrase, not one move over and over), or join two musics whose bars
    are on average no nearer than ``linkage`` (average linkage: a music does not chain on through a
    song of one texture) or whose mean ``intensity`` differs by more than ``intensity_gap``.  Every
    bar of a music after its first repeats the first.

    Args:
        blocks: (N − block + 1, N − block + 1) ``bar_features.block_distance`` of the song's bars.
        context: (N, N) :func:`context_distance` of the same bars.
        intensity: (N,) :func:`bar_intensity` of the same bars, or None.
        bar_distance: (N, N) ``bar_features.music_distance``, or None (no check of single bars).
    """
    b = np.asarray(blocks, dtype=float)
    c = np.asarray(context, dtype=float)
    nb = b.shape[0]
    n = c.shape[0]
    out = np.full(n, -1, dtype=np.int64)
    i, j = np.triu_indices(nb, min_lag)
    if i.size == 0:
        return out
    dist = b[i, j]
    limit = min(float(np.quantile(dist, share)), cap)
    if bar_distance is not None:                 # every bar of a repeated block repeats its partner
        worst = np.max(np.stack([bar_distance[i + k, j + k] for k in range(block)]), axis=0)
        dist = np.where(worst < max_bar_distance, dist, np.inf)
    owner = np.arange(n)                                       # each bar's music
    members = [[k] for k in range(n)]
    for q in np.argsort(dist, kind="stable"):
        if dist[q] > limit:
            break
        for k in range(block):
            ra, rb = owner[i[q] + k], owner[j[q] + k]
            if ra == rb:
                continue
            a_bars, b_bars = np.asarray(members[ra]), np.asarray(members[rb])
            if a_bars.size + b_bars.size > max_occurrences:
                continue
            if np.min(np.abs(a_bars[:, None] - b_bars[None, :])) < min_gap:
                continue
            if np.mean(np.minimum(c[np.ix_(a_bars, b_bars)], 2 * linkage)) >= linkage:
                continue
            if intensity is not None and abs(intensity[a_bars].mean() - intensity[b_bars].mean()) > intensity_gap:
                continue
            owner[b_bars] = ra
            members[ra].extend(members[rb])
            members[rb] = []
    for group in members:
        if len(group) > 1:
            group = sorted(group)
            out[group[1:]] = group[0]
    return out


def novelty(bar_distance: np.ndarray, half: int = NOVELTY_HALF_BARS) -> np.ndarray:
    """(N,) checkerboard novelty at each bar line n (between bars n − 1 and n): the mean distance
    between the ``half`` bars before and after it minus the mean distance within each side."""
    d = np.asarray(bar_distance, dtype=float)
    n = d.shape[0]
    out = np.zeros(n)
    for i in range(1, n):
        a = slice(max(0, i - half), i)
        b = slice(i, min(n, i + half))
        if a.stop - a.start < 2 or b.stop - b.start < 2:
            continue
        across = d[a, b].mean()
        within = 0.5 * (_mean_off_diagonal(d[a, a]) + _mean_off_diagonal(d[b, b]))
        out[i] = across - within
    return out


def _mean_off_diagonal(x: np.ndarray) -> float:
    k = x.shape[0]
    return float((x.sum() - np.trace(x)) / max(k * k - k, 1))


def repeat_run_edges(repeat_of: np.ndarray, *, min_bars: int = MIN_SECTION_BARS) -> list[int]:
    """Bars where a passage that repeats earlier music starts or ends: the edges of the runs of at least
    ``min_bars`` consecutive bars that repeat bars the same distance back (``repeat_of (N,)``)."""
    r = np.asarray(repeat_of)
    n = r.size
    lag = np.where(r >= 0, np.arange(n) - r, -1)
    edges, start = [], 0
    for i in range(1, n + 1):
        if i == n or lag[i] != lag[start]:
            if lag[start] > 0 and i - start >= min_bars:
                edges.extend([start, i])
            start = i
    return sorted({e for e in edges if 0 < e < n})


def section_boundaries(bar_distance: np.ndarray, repeat_of: np.ndarray | None = None, *,
                       half: int = NOVELTY_HALF_BARS, min_bars: int = MIN_SECTION_BARS) -> list[int]:
    """Bar indices that start a section (0 first): where a repeated passage starts or ends
    (:func:`repeat_run_edges`), then novelty peaks, strongest first, above the median novelty plus one
    MAD; every two at least ``min_bars`` apart and from the ends."""
    n = bar_distance.shape[0]
    if n == 0:
        return []
    nov = novelty(bar_distance, half)
    inner = nov[min_bars:n - min_bars + 1] if n > 2 * min_bars else np.zeros(0)
    floor = float(np.median(inner) + np.median(np.abs(inner - np.median(inner)))) if inner.size else np.inf
    peaks = [int(i) for i in np.argsort(-nov, kind="stable") if nov[i] > max(floor, 0.0)]
    runs = repeat_run_edges(repeat_of, min_bars=min_bars) if repeat_of is not None else []
    chosen = [0]
    for i in runs + peaks:
        if i < min_bars or i > n - min_bars:
            continue
        if all(abs(i - c) >= min_bars for c in chosen):
            chosen.append(i)
    return sorted(chosen)


def aligned_distance(context: np.ndarray, section: tuple[int, int], earlier: tuple[int, int]) -> float:
    """How far ``section`` (start, stop) is from repeating ``earlier``: the mean context distance of its
    bars to the earlier section's bars aligned bar for bar, at the best alignment that overlaps at least
    half of the shorter one (inf for none)."""
    (a, b), (fa, fb) = section, earlier
    need = max(1, (min(b - a, fb - fa) + 1) // 2)
    best = np.inf
    for shift in range(fa - b + 1, fb - a):                  # bar a + k against bar a + k + shift
        lo, hi = max(a, fa - shift), min(b, fb - shift)
        if hi - lo >= need:
            k = np.arange(lo, hi)
            best = min(best, float(np.mean(np.minimum(context[k, k + shift], 4.0))))
    return best


def label_sections(starts: list[int], n: int, context: np.ndarray) -> tuple:
    """Sections for the given ``starts`` with letters by the earlier section each repeats (module doc):
    ``context (n, n)`` :func:`context_distance`, so a section repeats another where its phrases do,
    not where single bars of one instrument happen to sound alike."""
    stops = starts[1:] + [n]
    sections: list[Section] = []
    letters = iter(string.ascii_uppercase)
    firsts: dict[str, tuple[int, int]] = {}                  # letter -> (start, stop) of its first section
    for a, b in zip(starts, stops):
        best, best_letter = np.inf, None
        for letter, (fa, fb) in firsts.items():
            dist = aligned_distance(context, (a, b), (fa, fb))
            if dist < best:
                best, best_letter = dist, letter
        if best_letter is not None and best < SAME_SECTION_DISTANCE:
            label = best_letter
        elif best_letter is not None and best < VARIANT_SECTION_DISTANCE:
            label = best_letter + "′"
        else:
            label = next(letters, "Z")
            firsts[label] = (a, b)
        if sections and sections[-1].label == label:          # the same music goes on: one section
            sections[-1] = Section(sections[-1].start, b, label)
        else:
            sections.append(Section(a, b, label))
    return tuple(sections)


def intensity_level(music: BarMusic) -> np.ndarray:
    """(N,) how intense each bar is, in natural units about its song's median bar: the mean of its
    loudness over 6 dB, the log2 of its spectral flux over the median's (a doubling is 1) and its
    onsets per beat over the median's (one more onset a beat is 1).  Bars outside the song: 0."""
    inside = music.inside
    out = np.zeros(len(music))
    if not np.any(inside):
        return out
    loud = np.asarray(music.loudness, dtype=float)[inside]
    flux = np.maximum(np.asarray(music.flux, dtype=float)[inside], 1e-9)
    onsets = np.asarray(music.onsets, dtype=float)[inside]
    out[inside] = ((loud - np.median(loud)) / LOUDNESS_UNIT_DB + np.log2(flux / np.median(flux))
                   + (onsets - np.median(onsets))) / 3.0
    return out


def bar_intensity(music: BarMusic, *, smooth: int = INTENSITY_SMOOTH_BARS,
                  bandwidth: float = INTENSITY_BANDWIDTH) -> np.ndarray:
    """(N,) each bar's intensity as a quantile within the song (module doc); 0 for bars outside it.

    The quantile is the song's distribution of :func:`intensity_level` (smoothed over ``smooth``
    bars) blurred by a Gaussian of ``bandwidth`` natural units: q_n = mean_m Φ((z_n − z_m) / h).
    Bars of about one level share one quantile, so a song of even loudness stays near 0.5 (its
    noise is not spread over the whole range) and one of quiet verses and loud choruses spans it.
    """
    from scipy.special import ndtr

    inside = music.inside
    out = np.zeros(len(music))
    if inside.sum() < 2:
        out[inside] = 0.5
        return out
    z = intensity_level(music)[inside]
    if smooth > 1:
        kernel = np.ones(smooth) / smooth
        padded = np.pad(z, (smooth // 2, smooth - 1 - smooth // 2), mode="edge")
        z = np.convolve(padded, kernel, mode="valid")
    out[inside] = ndtr((z[:, None] - z[None, :]) / bandwidth).mean(axis=1)
    return out


def _inside_bars(music: BarMusic) -> BarMusic:
    keep = music.inside
    return BarMusic(**{f: getattr(music, f)[keep] for f in BarMusic.__dataclass_fields__})


def analyse_song(music: BarMusic) -> SongStructure:
    """The structure of a song from its per-bar descriptors (see the module doc; the constants are read
    when it is called, so a probe may set them)."""
    n = len(music)
    inside = np.flatnonzero(music.inside)
    context = np.full((n, n), np.inf)
    repeat_of = np.full(n, -1, dtype=np.int64)
    if inside.size == 0:
        return SongStructure(bars=np.asarray(music.bars), repeat_of=repeat_of, sections=(Section(0, n, "A"),),
                             intensity=np.zeros(n), context=context)
    d = music_distance(_inside_bars(music))
    context[np.ix_(inside, inside)] = context_distance(d)
    intensity = bar_intensity(music)
    found = find_repeats(block_distance(d, BLOCK_BARS), context[np.ix_(inside, inside)], share=REPEAT_SHARE,
                         cap=REPEAT_DISTANCE, min_gap=MIN_LOOP_BARS, linkage=LINKAGE_DISTANCE,
                         intensity=intensity[inside], intensity_gap=REPEAT_INTENSITY_GAP,
                         max_occurrences=MAX_OCCURRENCES, bar_distance=d, max_bar_distance=MAX_BAR_DISTANCE)
    repeat_of[inside[found >= 0]] = inside[found[found >= 0]]
    inner = label_sections(section_boundaries(d, found), inside.size, context[np.ix_(inside, inside)])
    # the bars outside the song (only ever at its ends) join the first and the last section
    starts = [0] + [int(inside[s.start]) for s in inner[1:]]
    stops = starts[1:] + [n]
    sections = tuple(Section(a, b, s.label) for a, b, s in zip(starts, stops, inner))
    return SongStructure(bars=np.asarray(music.bars), repeat_of=repeat_of, sections=sections,
                         intensity=intensity, context=context)
