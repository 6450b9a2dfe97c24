"""`companion demo`: a short printout of the dual-quaternion algebra (companion.algebra).

Composes two poses, checks them against 4x4 matrices, takes the screw log and exp, moves a
point, integrates a constant body twist, and converts an ENU/FLU attitude to MAVLink's NED/FRD.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

from companion.algebra.dual_quaternion import DualQuaternion
from companion.algebra.frames import enu_to_ned, quat_enu_flu_to_ned_frd, quat_ned_frd_to_enu_flu
from companion.algebra.quaternion import Quaternion
from companion.algebra.twist import integrate_body_twist, pose_error


def _digits(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer 1..15, got {text!r}") from None
    if not 1 <= n <= 15:
        raise argparse.ArgumentTypeError(f"expected an integer 1..15, got {n}")
    return n


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--digits", type=_digits, default=4, help="decimals to print (1..15, default 4)")


def _fmt(v: Sequence[float], d: int) -> str:
    return "(" + ", ".join(f"{float(a):+.{d}f}" for a in v) + ")"


def _pose(X: DualQuaternion, d: int) -> str:
    axis, ang = X.rotation().to_axis_angle()
    t = _fmt(X.translation(), d)
    return f"rotate {math.degrees(ang):.{min(d, 2)}f} deg about {_fmt(axis, d)}, then translate {t}"


Mat4 = Sequence[Sequence[float]]


def _matmul(a: Mat4, b: Mat4) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)) for i in range(4))


def run(args: argparse.Namespace) -> int:
    d = args.digits
    print("cargo-dq: dual-quaternion algebra demo (Hamilton, w-first, ENU/FLU inside)")
    print()
    A = DualQuaternion.from_rotation_translation(
        Quaternion.from_axis_angle((0, 0, 1), math.pi / 2), (1, 0, 0)
    )
    B = DualQuaternion.from_rotation_translation(
        Quaternion.from_axis_angle((1, 0, 0), math.pi / 6), (0, 2, 0)
    )
    C = A * B
    print("1. compose two poses")
    print(f"   A     = {_pose(A, d)}")
    print(f"   B     = {_pose(B, d)}")
    print(f"   A ⊗ B = {_pose(C, d)}")
    M = _matmul(A.to_matrix(), B.to_matrix())
    err = max(abs(M[i][j] - C.to_matrix()[i][j]) for i in range(4) for j in range(4))
    print(f"   max |(A⊗B) - (M_A·M_B)| over the 4x4 matrices = {err:.1e}")
    print(f"   |A ⊗ B| (dual number) = {_fmt(C.norm(), d)}  (unit: (1, 0))")
    print()
    print("2. screw log and exp")
    lg = C.log()
    print(f"   log(A⊗B)      = real {_fmt(lg.real_vec, d)}  dual {_fmt(lg.dual_vec, d)}")
    back = lg.exp()
    print(f"   exp(log(A⊗B)) = {_fmt(back.as_tuple(), d)}")
    print(f"   A ⊗ B         = {_fmt(C.canonical().as_tuple(), d)}")
    half = C.power(0.5)
    print(f"   halfway along the screw: {_pose(half, d)}")
    print()
    print("3. transform a point")
    p = (1.0, 2.0, 3.0)
    print(f"   A · p, p = {_fmt(p, 1)}:  R p + t = {_fmt(A.transform_point(p), d)}")
    E = pose_error(C, A)
    print(f"   pose error A* ⊗ (A⊗B) is B again: {_pose(E, d)}")
    print()
    print("4. integrate a constant body twist (1 m/s forward, 0.5 rad/s yaw) for 4π s: a 2 m circle")
    xi = DualQuaternion.from_vectors((0, 0, 0.5), (1, 0, 0))
    X = DualQuaternion.identity()
    n = 100
    for _ in range(n):
        X = integrate_body_twist(X, xi, 4 * math.pi / n)
    yaw = math.degrees(X.rotation().to_euler_zyx()[2])
    tr = _fmt(X.translation(), d)
    print(f"   closed form: back at the origin, yaw 0; integrated: {tr}, yaw {yaw:.1e} deg")
    print()
    print("5. ENU/FLU attitude to MAVLink NED/FRD")
    q = Quaternion.from_euler_zyx(math.radians(5), math.radians(-10), 0.0)
    q_ned = Quaternion(*quat_enu_flu_to_ned_frd(q))
    r, pt, y = (math.degrees(a) for a in q_ned.to_euler_zyx())
    print(f"   ENU: roll 5, pitch -10 (nose up, FLU), yaw 0 (facing east): q = {_fmt(q, d)}")
    print(f"   NED: q = {_fmt(q_ned, d)} = roll {r:.2f}, pitch {pt:.2f} (nose up, FRD), yaw {y:.2f} deg")
    print(f"   and back: {_fmt(quat_ned_frd_to_enu_flu(q_ned), d)}")
    print(f"   position 1 m east, 2 m north, 3 m up = NED {_fmt(enu_to_ned((1, 2, 3)), 1)}")
    return 0
