"""The Allan deviation of a log larger than memory: :func:`allan_deviation_chunked` gives
:func:`imulab.core.allan.allan_deviation`'s result bit for bit from chunks of samples read in
order, through the C core's out-of-core stream (two passes: the mean, then the phase and the
sums; the noise identification's decimated points gathered on the way).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from imulab import _core
from imulab.core.allan import (
    MIN_SAMPLES,
    AllanResult,
    TauSpec,
    _axis_notes,
    _check_fs,
    _find_bad_sample,
    _result,
    tau_grid,
)
from imulab.core.allan_ci import (
    NOISE_ID_MAX_POINTS,
    NOISE_ID_MIN_POINTS,
    aligned_empty,
    carry_over,
)
from imulab.errors import InputError

# --- out of core ---------------------------------------------------------------------------

#: A callable returning a fresh iterator over the samples of one channel, in order, as 1-d
#: float64 chunks of any lengths (it is called twice: the C stream makes two passes).
ChunkSource = Callable[[], Iterable[np.ndarray]]
#: progress(done, total): samples processed so far over both passes (total = 2 n).
Progress = Callable[[int, int], None]


class _Decimator:
    """The noise identification's points X[0], X[m], ... (at most NOISE_ID_MAX_POINTS per tau)
    gathered from the phase chunks of a stream, so the streamed alpha equals the in-memory one.
    """

    def __init__(self, n: int, m: np.ndarray) -> None:
        self.m = m
        count = np.minimum(-(-(n + 1) // m), NOISE_ID_MAX_POINTS)
        self.points = [np.zeros(int(c)) for c in count]  # X[0] = 0
        self.last = (count - 1) * m  # largest phase index wanted per tau

    def take(self, x: np.ndarray, first: int) -> None:
        """Gather from x = X[first .. first + len(x))."""
        end = first + x.size - 1
        for j, mj in enumerate(self.m):
            lo = -(-first // int(mj)) * int(mj)
            hi = min(end, int(self.last[j]))
            if lo <= hi:
                idx = np.arange(lo, hi + 1, int(mj))
                self.points[j][idx // mj] = x[idx - first]

    def alpha(self) -> tuple[np.ndarray, list[str]]:
        """alpha (n_tau,) and notes, as :func:`~imulab.core.allan_ci.identify_noise_c` on the
        whole phase."""
        raw = np.empty(self.m.size)
        one = np.ones(1)
        for j, pts in enumerate(self.points):
            _core.allan_noise_id(pts, one, raw[j : j + 1], NOISE_ID_MAX_POINTS, NOISE_ID_MIN_POINTS)
        return carry_over(raw)


def stream_ring_bytes(n: int, m_max: int) -> int:
    """Bytes of the ring buffer an out-of-core AVAR over n samples up to m_max holds."""
    return 8 * int(_core.allan_stream_ring_len(int(n), int(m_max)))


def _stream_channel(
    chunks: ChunkSource, n: int, m: np.ndarray, report: Callable[[int], None]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """AVAR (n_tau,), terms, alpha and notes of one channel over two passes of chunks;
    report(done) after every chunk, done = samples of both passes so far (0 .. 2 n)."""
    mf = m.astype(np.float64)
    state = np.zeros(int(_core.ALLAN_STREAM_WORDS))
    ring_len = int(_core.allan_stream_ring_len(n, int(m.max())))
    try:
        ring = aligned_empty(ring_len)
    except MemoryError:
        raise InputError(
            f"taus: the longest tau ({int(m.max()):,} samples) needs a {8 * ring_len / 1e9:.1f} GB "
            "window of the phase in memory, more than is available: ask for shorter taus"
        ) from None
    sums = np.empty((2, m.size))
    _core.allan_stream_init(state, n, mf, ring, sums)
    seen = 0
    for chunk in chunks():
        y = np.ascontiguousarray(chunk, dtype=np.float64)
        if y.ndim != 1 or seen + y.size > n:
            raise InputError(f"samples: the chunks hold more than the {n:,} samples announced")
        try:
            _core.allan_stream_mean(state, y)
        except ValueError:
            raise _find_bad_sample(y, seen) or InputError("samples: bad chunk") from None
        seen += y.size
        report(seen)
    if seen != n:
        raise InputError(f"samples: the chunks hold {seen:,} samples, {n:,} announced")
    try:
        _core.allan_stream_begin_phase(state, ring)
    except ValueError as exc:
        raise InputError(f"samples: {exc}") from None
    dec = _Decimator(n, m)
    seen = 0
    for chunk in chunks():
        y = np.ascontiguousarray(chunk, dtype=np.float64)
        if seen + y.size > n:
            raise InputError("samples: the second pass gave more samples than the first")
        x = np.empty(y.size)
        _core.allan_stream_feed(state, mf, ring, sums, y, out_x=x)
        dec.take(x, seen + 1)
        seen += y.size
        report(n + seen)
    if seen != n:
        raise InputError("samples: the second pass gave fewer samples than the first")
    avar = np.empty(m.size)
    terms = np.empty(m.size)
    _core.allan_stream_finish(state, mf, sums, avar, terms)
    alpha, notes = dec.alpha()
    return avar, terms.astype(np.int64), alpha, notes


def allan_deviation_chunked(
    channels: list[ChunkSource],
    n: int,
    fs: float,
    taus: TauSpec = "octave",
    *,
    progress: Progress | None = None,
) -> AllanResult:
    """:func:`allan_deviation` of rate samples read in chunks, in bounded memory.

    Every channel is streamed twice through the C core (the mean, then the phase and the
    second-difference sums block by block); the memory held is one chunk, the ring buffer of
    2 m_max + 4096 phase points (:func:`stream_ring_bytes`) and the noise identification's
    decimated points. The result equals :func:`allan_deviation` on the whole (n, k) array bit
    for bit (AVAR, alpha, edf, bounds).

    Parameters
    ----------
    channels : list of k ChunkSource
        One callable per axis, each returning a fresh iterator of 1-d chunks [unit of y].
    n : int
        Number of samples of every channel.
    fs : float
        Sample rate in Hz.
    taus : as :func:`allan_deviation`
    progress : callable(done, total) or None
        Called after every chunk; total = 2 n k (two passes per channel).

    Returns
    -------
    AllanResult, adev (n_tau,) for one channel, (n_tau, k) for several.
    """
    fs_f = _check_fs(fs)
    if not channels:
        raise InputError("samples: expected at least one channel")
    if n < MIN_SAMPLES:
        raise InputError(
            f"samples: too few samples for an Allan deviation: {n} (need at least {MIN_SAMPLES})"
        )
    m = tau_grid(int(n), fs_f, taus)
    k = len(channels)
    avar = np.empty((m.size, k))
    alpha = np.empty((m.size, k), dtype=np.int64)
    terms = np.zeros(m.size, dtype=np.int64)
    notes: list[str] = []
    for c, source in enumerate(channels):

        def report(done: int, c: int = c) -> None:
            if progress is not None:
                progress(2 * n * c + done, 2 * n * k)

        avar[:, c], terms, alpha[:, c], axis_notes = _stream_channel(source, int(n), m, report)
        _axis_notes(notes, axis_notes, c, k)
    return _result(m, fs_f, int(n), avar, terms, alpha, notes, squeeze=k == 1)
