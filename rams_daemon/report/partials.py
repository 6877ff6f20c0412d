"""Mergeable, order-free accumulators for the report's per-run state.

A fleet report reads files on many workers and merges their partial states.
For the merge to give exactly what one pass over all files gives, whatever
the grouping and order, every state here is a function of the *set* of values
added: integer counts, sums kept exactly as integers, and a plot series that
keeps the earliest point per power-of-two time bucket.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Sequence

SCALE_BITS = 80  # sums in units of 2**-80: exact for every value above 2**-28 (~4e-9)
_S1 = float(2**SCALE_BITS)
_S2 = float(2 ** (2 * SCALE_BITS))


class ExactMoments:
    """Mean and sample standard deviation from exact integer sums (merge = add).

    Unlike a Welford update, the result does not depend on the order values
    arrive in, so per-file partials merge to the single-pass figure bit for bit.
    """

    __slots__ = ("n", "s1", "s2")

    def __init__(self) -> None:
        self.n, self.s1, self.s2 = 0, 0, 0

    def add(self, x: float) -> None:
        self.n += 1
        self.s1 += int(x * _S1)  # scaling by a power of two is exact; int() drops bits below 2**-80
        self.s2 += int(x * x * _S2)

    def add_many(self, xs: Sequence[float]) -> None:
        """``add`` of every value: the same integers, summed in C."""
        self.n += len(xs)
        self.s1 += sum(map(int, map(_S1.__mul__, xs)))
        self.s2 += sum(map(int, map(_S2.__mul__, map(operator.mul, xs, xs))))

    def merge(self, other: ExactMoments) -> None:
        self.n += other.n
        self.s1 += other.s1
        self.s2 += other.s2

    @property
    def mean(self) -> float:
        return self.s1 / (self.n << SCALE_BITS) if self.n else 0.0  # int / int rounds correctly

    @property
    def sd(self) -> float:
        n = self.n
        if n < 2:
            return 0.0
        num = n * self.s2 - self.s1 * self.s1
        return math.sqrt(max(0, num) / ((n * (n - 1)) << (2 * SCALE_BITS)))


SeriesPoint = tuple[int, float | None, str]  # (capture_ns, R or None, tier)


def _key(p: SeriesPoint) -> tuple:
    return (p[0], -1.0 if p[1] is None else p[1], p[2])


class Series:
    """R(t) and tier for plots in at most ``limit`` points: the earliest point of each
    time bucket, the bucket width the smallest power of two of nanoseconds that fits.

    That choice depends only on the set of points, so merging partials is exact.
    """

    __slots__ = ("limit", "shift", "buckets")

    def __init__(self, limit: int = 2000, shift: int = 20):
        self.limit = limit
        self.shift = shift  # bucket width 2**shift ns (2**20 ns ~ 1 ms to start)
        self.buckets: dict[int, SeriesPoint] = {}

    def add(self, ns: int, r: float | None, tier: str) -> None:
        p = (ns, r, tier)
        b = ns >> self.shift
        cur = self.buckets.get(b)
        if cur is None or _key(p) < _key(cur):
            self.buckets[b] = p
            if len(self.buckets) > self.limit:
                self._coarsen(self.shift + 1)

    def add_many(self, points: Iterable[SeriesPoint]) -> None:
        """``add`` of every point (a later point never displaces an earlier one in its bucket)."""
        buckets, shift, limit = self.buckets, self.shift, self.limit
        for p in points:
            b = p[0] >> shift
            cur = buckets.get(b)
            if cur is None:
                buckets[b] = p
                if len(buckets) > limit:
                    self._coarsen(shift + 1)
                    buckets, shift = self.buckets, self.shift
            elif cur[0] >= p[0] and _key(p) < _key(cur):
                buckets[b] = p

    def _coarsen(self, shift: int) -> None:
        while True:
            out: dict[int, SeriesPoint] = {}
            for p in self.buckets.values():
                b = p[0] >> shift
                cur = out.get(b)
                if cur is None or _key(p) < _key(cur):
                    out[b] = p
            self.buckets, self.shift = out, shift
            if len(out) <= self.limit:
                return
            shift += 1

    def merge(self, other: Series) -> None:
        shift = max(self.shift, other.shift)
        if shift != self.shift:
            self._coarsen(shift)
        for p in other.buckets.values():
            b = p[0] >> shift
            cur = self.buckets.get(b)
            if cur is None or _key(p) < _key(cur):
                self.buckets[b] = p
        if len(self.buckets) > self.limit:
            self._coarsen(shift + 1)

    def points(self) -> list[tuple[float, float | None, str]]:
        """(seconds, R, tier) in time order."""
        return [(ns / 1e9, r, tier) for ns, r, tier in sorted(self.buckets.values(), key=_key)]


class Segments:
    """Tier switches of a run read in pieces: switches inside each piece, plus one
    where a piece ends on another tier than the next (in input order) begins on."""

    __slots__ = ("pieces", "key")

    def __init__(self, key: tuple = (0,)):
        self.key = key  # where the piece being added to sits in the input order
        self.pieces: dict[tuple, list] = {}  # key -> [first tier, last tier, switches inside]

    def add(self, tier: str) -> None:
        piece = self.pieces.get(self.key)
        if piece is None:
            self.pieces[self.key] = [tier, tier, 0]
        else:
            if tier != piece[1]:
                piece[2] += 1
            piece[1] = tier

    def add_many(self, tiers: Sequence[str]) -> None:
        """``add`` of every tier, in order."""
        if not tiers:
            return
        inside = sum(map(operator.ne, tiers, tiers[1:]))
        piece = self.pieces.get(self.key)
        if piece is None:
            self.pieces[self.key] = [tiers[0], tiers[-1], inside]
        else:
            piece[2] += inside + (tiers[0] != piece[1])
            piece[1] = tiers[-1]

    def rekey(self, key: tuple) -> None:
        """Place a fresh single-file partial at ``key`` (e.g. its file's index in the input)."""
        if self.key in self.pieces:
            self.pieces[key] = self.pieces.pop(self.key)
        self.key = key

    def merge(self, other: Segments) -> None:
        for k, piece in other.pieces.items():
            if k in self.pieces:
                raise ValueError(f"two partials at the same input position {k}")
            self.pieces[k] = list(piece)

    @property
    def switches(self) -> int:
        ordered = [self.pieces[k] for k in sorted(self.pieces)]
        inside = sum(p[2] for p in ordered)
        return inside + sum(a[1] != b[0] for a, b in zip(ordered, ordered[1:]))
