"""The hand tracker (the paper's infrared tracker), numpy only: which samples exist, and their noise.

Sample i of an episode is taken at t_i = i / rate_hz (s from the episode start) and is the hand
body's position at the latest control tick at or before t_i (`sample_ticks`); it reaches the robot
`latency` s later. Each sample gets Gaussian noise (sd `noise` per axis) and is lost with
probability `dropout` (a lost sample is a row of NaN). The noise and the losses of sample i come
from `TrackerStream`, a function of (episode seed, i) alone — blocks of `CHUNK` samples, block c
drawn from `SeedSequence(seed, spawn_key=(TRACKER_STREAM, c))` — so the physics runner (one tick at
a time) and the timing-only mode (whole steps at once) see the very same samples for the same seed,
and the human's stream (`draw.draw_episode`) is untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["CHUNK", "TRACKER_STREAM", "TrackerSpec", "TrackerStream", "sample_range", "sample_ticks"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The tracker's random stream (spawn key) beside the human's: see `draw.aux_rng`.
TRACKER_STREAM = 12
CHUNK = 4096


@dataclass(frozen=True)
class TrackerSpec:
    """The tracker's rate (Hz), position noise (m, sd per axis), latency (s) and dropout probability."""

    rate_hz: float = 100.0
    noise: float = 0.005
    latency: float = 0.02
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"tracker.rate_hz must be > 0 (got {self.rate_hz})")
        if not (self.noise >= 0 and self.latency >= 0 and 0 <= self.dropout < 1):
            raise ValueError(f"tracker: noise, latency must be ≥ 0 and dropout in [0, 1) (got {self})")


def sample_range(t0: float, t1: float, rate_hz: float) -> tuple[int, int]:
    """Indices [i0, i1) of the samples taken at t0 ≤ t_i ≤ t1."""
    return math.ceil(t0 * rate_hz - 1e-9), math.floor(t1 * rate_hz + 1e-9) + 1


def sample_ticks(i0: int, i1: int, rate_hz: float, control_dt: float) -> IntArray:
    """The control tick whose hand position samples i0..i1−1 read (the latest tick at or before t_i)."""
    t = np.arange(i0, i1) / rate_hz
    return np.floor(t / control_dt + 1e-9).astype(np.int64)


class TrackerStream:
    """One episode's tracker noise and dropouts, by global sample index (module docstring)."""

    def __init__(self, spec: TrackerSpec, seed: int) -> None:
        self.spec = spec
        self.seed = int(seed)
        self._chunks: dict[int, tuple[FloatArray, NDArray[np.bool_]]] = {}
        self._by_axis: dict[int, tuple[FloatArray, NDArray[np.bool_]]] = {}  # `observe_into`'s blocks
        self._rows: dict[int, tuple[list[float], list[bool]]] = {}  # `sample_one`'s

    def _chunk(self, c: int) -> tuple[FloatArray, NDArray[np.bool_]]:
        got = self._chunks.get(c)
        if got is None:
            got = self._draw(c)
            self._chunks[c] = got
            if len(self._chunks) > 4:  # a step needs at most two blocks; keep memory flat
                del self._chunks[min(self._chunks)]
        return got

    def _draw(self, c: int) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Block c: the noise of its samples (CHUNK, 3), then which are lost."""
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(TRACKER_STREAM, c)))
        noise = rng.standard_normal((CHUNK, 3)) * self.spec.noise
        # the losses are the block's last draws: with no dropout they need not be drawn
        lost = rng.random(CHUNK) < self.spec.dropout if self.spec.dropout > 0 else np.zeros(CHUNK, dtype=bool)
        return noise, lost

    def observe_into(self, i0: int, positions: FloatArray, out: FloatArray) -> None:
        """`observe` coordinate-major: positions and out (3, n), out[:, j] = sample i0 + j."""
        n = positions.shape[1]
        i = i0
        while i < i0 + n:
            c, j = divmod(i, CHUNK)
            take = min(CHUNK - j, i0 + n - i)
            got = self._by_axis.get(c)
            if got is None:  # blocks are read in order: keep this one and the one before
                noise, lost = self._chunks[c] if c in self._chunks else self._draw(c)
                got = (np.ascontiguousarray(noise.T), lost)
                self._by_axis = {k: v for k, v in self._by_axis.items() if k == c - 1}
                self._by_axis[c] = got
            sl = slice(i - i0, i - i0 + take)
            np.add(positions[:, sl], got[0][:, j : j + take], out=out[:, sl])
            if self.spec.dropout > 0:
                out[:, sl][:, got[1][j : j + take]] = np.nan
            i += take

    def rows(self, c: int) -> tuple[list[float], list[bool]]:
        """Block c's noise as Python floats in one flat list (x0, y0, z0, x1, …) and its losses as a
        list: what `sample_one` adds (converted once a block; the block before is kept too)."""
        got = self._rows.get(c)
        if got is None:
            noise, lost = self._chunk(c)
            got = (noise.ravel().tolist(), lost.tolist())
            self._rows = {k: v for k, v in self._rows.items() if k == c - 1}
            self._rows[c] = got
        return got

    def sample_one(self, i: int, x: float, y: float, z: float) -> tuple[float, float, float] | None:
        """`observe_one` in Python floats (the same additions): sample i of the position (x, y, z),
        None if it is lost. The block's noise is kept as Python floats too (converted once a block),
        in one flat list (x0, y0, z0, x1, …): a list per row would be 4096 lists that Python's
        garbage collector tracks and scans for as long as the block is in use."""
        c, j = divmod(i, CHUNK)
        got = self._rows.get(c) or self.rows(c)
        if got[1][j]:
            return None
        flat, k = got[0], 3 * j
        return x + flat[k], y + flat[k + 1], z + flat[k + 2]

    def noise_rows(self, i0: int, i1: int) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The noise (n, 3) of samples i0..i1−1 and which are lost (n,): what `sample_one` adds."""
        parts: list[tuple[FloatArray, NDArray[np.bool_]]] = []
        i = i0
        while i < i1:
            c, j = divmod(i, CHUNK)
            take = min(CHUNK - j, i1 - i)
            noise, lost = self._chunk(c)
            parts.append((noise[j : j + take], lost[j : j + take]))
            i += take
        if len(parts) == 1:
            return parts[0]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def observe_one(self, i: int, position: FloatArray, out: FloatArray) -> None:
        """Sample i of the true position (3,) into `out` (3,): what `observe` gives, without arrays."""
        c, j = divmod(i, CHUNK)
        noise, lost = self._chunks.get(c) or self._chunk(c)
        if lost[j]:
            out[:] = np.nan
        else:
            np.add(position, noise[j], out=out)

    def observe(self, i0: int, positions: FloatArray) -> FloatArray:
        """The samples i0, i0+1, … of the true positions (n, 3): noisy, NaN rows where lost."""
        pos = np.asarray(positions, dtype=np.float64)
        n = pos.shape[0]
        out = np.empty((n, 3))
        i = i0
        while i < i0 + n:
            c, j = divmod(i, CHUNK)
            take = min(CHUNK - j, i0 + n - i)
            noise, lost = self._chunk(c)
            sl = slice(i - i0, i - i0 + take)
            out[sl] = pos[sl] + noise[j : j + take]
            out[sl][lost[j : j + take]] = np.nan
            i += take
        return out
