"""Per-call cost of the dual-quaternion algebra beside the equivalent numpy 4x4 computation.

    python benchmarks/bench_dq.py [--number N] [--repeat R]

For each operation: median over R repeats of (time of N calls)/N, in µs, for companion.algebra.dual_quaternion
(plain floats) and for numpy homogeneous matrices, in the same run, and their ratio
(numpy / dq: > 1 means the dual quaternion is faster). Before timing, each pair is checked to
compute the same numbers.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import timeit

import numpy as np

from companion.algebra.dual_quaternion import DualQuaternion
from companion.algebra.quaternion import Quaternion


def _np_homog(X: DualQuaternion) -> np.ndarray:
    return np.array(X.to_matrix(), dtype=float)


def _np_se3_log(M: np.ndarray) -> np.ndarray:
    """SE(3) log of a 4x4 matrix: twist (θ n, V⁻¹ t), the matrix counterpart of DQ log."""
    R = M[:3, :3]
    t = M[:3, 3]
    c = (np.trace(R) - 1.0) * 0.5
    th = math.acos(min(1.0, max(-1.0, c)))
    if th < 1e-8:
        return np.concatenate([np.zeros(3), t])
    w = th / (2.0 * math.sin(th)) * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    Vinv = (
        np.eye(3)
        - 0.5 * W
        + (1.0 / th**2) * (1.0 - th * math.sin(th) / (2.0 * (1.0 - math.cos(th)))) * (W @ W)
    )
    return np.concatenate([w, Vinv @ t])


def _np_adjoint(M: np.ndarray, xi: np.ndarray) -> np.ndarray:
    R = M[:3, :3]
    w = R @ xi[:3]
    return np.concatenate([w, R @ xi[3:] + np.cross(M[:3, 3], w)])


def _time(fn, number: int, repeat: int) -> float:
    runs = timeit.repeat(fn, number=number, repeat=repeat)
    return statistics.median(runs) / number * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=20000, help="calls per timing run (default 20000)")
    ap.add_argument("--repeat", type=int, default=7, help="timing runs; the median is reported (default 7)")
    args = ap.parse_args(argv)
    if args.number < 1 or args.repeat < 1:
        print("bench_dq: --number and --repeat must be positive", file=sys.stderr)
        return 2

    A = DualQuaternion.from_rotation_translation(Quaternion.from_axis_angle((1, 2, 3), 0.7), (1.0, -2.0, 0.5))
    B = DualQuaternion.from_rotation_translation(
        Quaternion.from_axis_angle((-2, 1, 0.5), 2.1), (0.3, 0.1, -4)
    )
    xi = DualQuaternion.from_vectors((0.1, -0.4, 0.9), (1.5, 0.2, -0.3))
    p = (0.4, -1.1, 2.3)
    qa, qb = A.rotation(), B.rotation()
    MA, MB = _np_homog(A), _np_homog(B)
    xi_np = np.array(xi.real_vec + xi.dual_vec)
    p_h = np.array([*p, 1.0])
    RA, RB = MA[:3, :3], MB[:3, :3]

    # same numbers first
    np.testing.assert_allclose(_np_homog(A * B), MA @ MB, atol=1e-12)
    lg = A.log()
    np.testing.assert_allclose(2.0 * np.array(lg.real_vec + lg.dual_vec), _np_se3_log(MA), atol=1e-12)
    ad = A.adjoint(xi)
    np.testing.assert_allclose(np.array(ad.real_vec + ad.dual_vec), _np_adjoint(MA, xi_np), atol=1e-12)
    np.testing.assert_allclose(A.transform_point(p), (MA @ p_h)[:3], atol=1e-12)
    np.testing.assert_allclose((qa * qb).to_rotation_matrix(), RA @ RB, atol=1e-12)

    cases = [
        ("DQ product  A*B", lambda: A * B, "4x4 matmul MA@MB", lambda: MA @ MB),
        ("DQ log", A.log, "SE(3) log of 4x4", lambda: _np_se3_log(MA)),
        ("adjoint Ad_A xi", lambda: A.adjoint(xi), "R w, R v + t x R w", lambda: _np_adjoint(MA, xi_np)),
        ("transform_point", lambda: A.transform_point(p), "MA @ [p, 1]", lambda: MA @ p_h),
        ("quat product", lambda: qa * qb, "3x3 matmul RA@RB", lambda: RA @ RB),
        ("DQ exp (screw)", lg.exp, "(no numpy twin)", None),
    ]
    print(
        f"cargo-dq bench_dq: Python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}"
    )
    print(f"median of {args.repeat} runs x {args.number} calls, µs per call; ratio = numpy / dq")
    print(f"{'operation':<18} {'dq µs':>8}   {'numpy equivalent':<20} {'numpy µs':>9} {'ratio':>6}")
    for name, f_dq, np_name, f_np in cases:
        t_dq = _time(f_dq, args.number, args.repeat)
        if f_np is None:
            print(f"{name:<18} {t_dq:8.3f}   {np_name:<20} {'':>9} {'':>6}")
            continue
        t_np = _time(f_np, args.number, args.repeat)
        print(f"{name:<18} {t_dq:8.3f}   {np_name:<20} {t_np:9.3f} {t_np / t_dq:6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
