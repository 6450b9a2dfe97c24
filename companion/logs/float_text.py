"""Floats as the run log writes them, `'%.10g' % x`, compiled: `g10_join(vals, seps, sep_ends, out)`
writes vals[0] seps[0] vals[1] seps[1] … as ASCII bytes into `out` and returns the length, or -1
when one value cannot be formatted here with certainty (the caller then uses Python's `%`).

Why compiled: a run-log row is ~60 floats, and CPython's `%.10g` costs ~0.5 µs each — the
largest part of the log. The text is Python's, byte for byte, by construction: 10 significant
digits correctly rounded, the exponent of the rounded value choosing fixed (−4 ≤ exp < 10) or
exponential notation (at least two exponent digits), insignificant trailing zeros and a bare
point removed, `nan`, `inf`, `-inf`, `-0`. The digits come from y = |x|·10^(9−exp) in double
arithmetic (one or two roundings, relative error < 3·2^−53, i.e. < 4e-6 on y < 10^10); the
rounding of y to an integer is certain unless its fraction is within 1e-4 of ½ (a true tie, or
too close to call), and then the value is given back to Python (-1), as are values whose scale
needs more than two exact powers of ten (|x| < 1e-35 or > 1e35, never seen in a run).
`tests/test_runlog_float_text.py` checks it against Python's `%` on millions of values.
"""

from __future__ import annotations

import math

import numpy as np

from companion.jit import jit

_P10 = np.array([10.0 ** k for k in range(23)])  # exact in binary64 up to 1e22
_TIE_TOL = 1e-4


@jit
def _digits10(a: float, p10: np.ndarray) -> tuple[int, int]:
    """(N, e): |x| = a ≈ N·10^(e−9) with N the 10 correctly rounded significant digits; N = -1
    when that cannot be decided here."""
    e = int(math.floor(math.log10(a)))  # noqa: RUF046 (numba types it as a float otherwise)
    for _ in range(4):
        p = 9 - e
        if 0 <= p <= 22:
            y = a * p10[p]
        elif 22 < p <= 44:
            y = (a * p10[22]) * p10[p - 22]
        elif -22 <= p < 0:
            y = a / p10[-p]
        elif -44 <= p < -22:
            y = (a / p10[22]) / p10[-p - 22]
        else:
            return -1, 0
        n = math.floor(y)
        frac = y - n
        if abs(frac - 0.5) < _TIE_TOL:
            return -1, 0
        if frac > 0.5:
            n += 1.0
        if n < 1e9:
            e -= 1
        elif n >= 1e10:
            e += 1
        else:
            return int(n), e
    return -1, 0


@jit
def _g10(x: float, out: np.ndarray, k: int, p10: np.ndarray, d: np.ndarray) -> int:
    """Write '%.10g' % x at out[k:]; the new end, or -1 (see `_digits10`)."""
    if math.isnan(x):
        out[k] = 110  # n
        out[k + 1] = 97  # a
        out[k + 2] = 110  # n
        return k + 3
    if x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0):
        out[k] = 45  # -
        k += 1
    a = abs(x)
    if math.isinf(a):
        out[k] = 105  # i
        out[k + 1] = 110  # n
        out[k + 2] = 102  # f
        return k + 3
    if a == 0.0:
        out[k] = 48
        return k + 1
    n, e = _digits10(a, p10)
    if n < 0:
        return -1
    for i in range(9, -1, -1):
        d[i] = 48 + n % 10
        n //= 10
    last = 9  # the last significant digit kept
    while last > 0 and d[last] == 48:
        last -= 1
    if -4 <= e < 10:
        if e >= 0:
            for i in range(e + 1):
                out[k] = d[i]
                k += 1
            if last > e:
                out[k] = 46  # .
                k += 1
                for i in range(e + 1, last + 1):
                    out[k] = d[i]
                    k += 1
        else:
            out[k] = 48
            out[k + 1] = 46
            k += 2
            for _ in range(-e - 1):
                out[k] = 48
                k += 1
            for i in range(last + 1):
                out[k] = d[i]
                k += 1
        return k
    out[k] = d[0]
    k += 1
    if last > 0:
        out[k] = 46
        k += 1
        for i in range(1, last + 1):
            out[k] = d[i]
            k += 1
    out[k] = 101  # e
    out[k + 1] = 45 if e < 0 else 43
    k += 2
    ae = -e if e < 0 else e
    if ae >= 100:
        out[k] = 48 + ae // 100
        k += 1
    out[k] = 48 + (ae // 10) % 10
    out[k + 1] = 48 + ae % 10
    return k + 2


@jit
def _g10_join(vals: np.ndarray, seps: np.ndarray, sep_ends: np.ndarray, out: np.ndarray,
              p10: np.ndarray) -> int:
    k = 0
    s0 = 0
    d = np.empty(10, np.uint8)  # the digits of one value
    for i in range(vals.shape[0]):
        k = _g10(vals[i], out, k, p10, d)
        if k < 0:
            return -1
        s1 = sep_ends[i]
        for j in range(s0, s1):
            out[k] = seps[j]
            k += 1
        s0 = s1
    return k


def g10_join(vals: np.ndarray, seps: np.ndarray, sep_ends: np.ndarray, out: np.ndarray) -> int:
    """`vals[i]` as '%.10g' followed by seps[sep_ends[i-1]:sep_ends[i]] (bytes as uint8), into
    `out` (uint8, at least 24 bytes per value plus the separators); the length, or -1."""
    return int(_g10_join(vals, seps, sep_ends, out, _P10))


def separators(texts: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The (seps, sep_ends) arrays of `g10_join` for one separator text after each value."""
    raw = [t.encode("ascii") for t in texts]
    seps = np.frombuffer(b"".join(raw), dtype=np.uint8).copy()
    ends = np.cumsum([len(r) for r in raw]).astype(np.int64) if raw else np.zeros(0, np.int64)
    return seps, ends


class G10Template:
    """A fixed sequence of floats, each followed by its separator text (ASCII): `text(vals)` is
    the joined text, or None when `g10_join` gives a value back (the caller formats with `%`)."""

    __slots__ = ("_ends", "_out", "_seps")

    def __init__(self, seps_after: list[str]) -> None:
        self._seps, self._ends = separators(seps_after)
        self._out = np.empty(24 * len(seps_after) + len(self._seps) + 16, np.uint8)

    def text(self, vals: tuple[float, ...]) -> str | None:
        n = _g10_join(np.array(vals), self._seps, self._ends, self._out, _P10)
        if n < 0:
            return None
        return self._out[:n].tobytes().decode("ascii")


def warm_up() -> None:
    """Load (or compile, the first time on a machine) the kernel now: the first row of a flight
    must not wait for it inside the control loop."""
    G10Template([","]).text((0.5,))


@jit
def _g10_table(f: np.ndarray, fidx: np.ndarray, dv: np.ndarray, doff: np.ndarray, kind: np.ndarray,
               nd: np.ndarray, seps: np.ndarray, kstart: np.ndarray, ends: np.ndarray, r0: int, r1: int,
               out: np.ndarray, row_end: np.ndarray, p10: np.ndarray) -> int:
    k = 0
    d = np.empty(10, np.uint8)
    nf = fidx.shape[0]
    for i in range(r0, r1):
        kd = kind[i - r0]
        if kd < 0:
            return i
        s0 = kstart[kd]
        s1 = ends[kd, 0]
        for s in range(s0, s1):
            out[k] = seps[s]
            k += 1
        for j in range(nf + nd[kd]):
            if j < nf:
                v = f[i - r0, fidx[j]]
            else:
                v = dv[doff[i - r0] + j - nf]
                if not math.isfinite(v):  # JSON writes null: Python's way
                    return i
            k = _g10(v, out, k, p10, d)
            if k < 0:
                return i
            s0 = s1
            s1 = ends[kd, j + 1]
            for s in range(s0, s1):
                out[k] = seps[s]
                k += 1
        row_end[i - r0] = k
    return r1


def g10_table(f: np.ndarray, fidx: np.ndarray, dv: np.ndarray, doff: np.ndarray, kind: np.ndarray,
              nd: np.ndarray, seps: np.ndarray, kstart: np.ndarray, ends: np.ndarray, r0: int, r1: int,
              out: np.ndarray, row_end: np.ndarray) -> int:
    """Lines of a table, row i of r0..r1 (f, kind, doff indexed from r0): the prefix of its kind
    kd = kind[i], then each value followed by its text — `f[i, fidx[j]]` for every j, then the
    kind's nd[kd] extra values `dv[doff[i]:]` (these must be finite) — the texts of kind kd being
    `seps[kstart[kd]:ends[kd, 0]]` (prefix), then `seps[ends[kd, j]:ends[kd, j + 1]]` after value
    j. Writes into `out` (ASCII, row i ending at row_end[i - r0]); returns r1, or the first row
    not written (a kind < 0, a value given back to Python, a non-finite extra value)."""
    return int(_g10_table(f, fidx, dv, doff, kind, nd, seps, kstart, ends, r0, r1, out, row_end, _P10))
