"""Quaternions: a small immutable value type over plain floats, and the project's convention.

Conventions (docs/conventions.md), shared by the whole `companion.algebra` package: Hamilton
product, w-first order (w, x, y, z), a unit quaternion ``q`` rotates a body vector into the
parent (inertial) frame as ``q ⊗ v ⊗ q*``. Dual quaternions (poses ``r + ε ½ t ⊗ r``) live in
`companion.algebra.dual_quaternion`, twist kinematics in `companion.algebra.twist`; both build
on the helpers here.

``Quaternion`` subclasses ``tuple`` (fast construction, unpacking and immutability) as the
4-tuple (w, x, y, z); its ``+``, ``-`` and ``*`` are the algebra's, not the tuple's. Vectors are
plain 3-tuples of floats. Only stdlib here: no numpy, no I/O.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Protocol

Vec3 = tuple[float, float, float]
Matrix3 = tuple[Vec3, Vec3, Vec3]


class MatrixLike(Protocol):
    """A matrix read as ``M[i][j]``: nested sequences of floats or a 2-D numpy array."""

    def __getitem__(self, i: int, /) -> Sequence[float]: ...

_new = tuple.__new__
_hypot = math.hypot
_sqrt = math.sqrt
_sin = math.sin
_cos = math.cos
_atan2 = math.atan2
# scalars for `*`: int/float first (fast), then any real incl. numpy scalars
_SCALAR = (int, float, numbers.Real)


def _sinc(x: float) -> float:
    """sin(x)/x, exact at 0."""
    if abs(x) < 1e-4:
        return 1.0 - x * x / 6.0
    return _sin(x) / x


def _dsinc_over_x(x: float) -> float:
    """(cos x − sin(x)/x)/x², i.e. sinc'(x)/x, smooth at 0 (→ −1/3)."""
    if abs(x) < 0.1:
        x2 = x * x
        return -1.0 / 3.0 + x2 * (1.0 / 30.0 - x2 * (1.0 / 840.0 - x2 * (1.0 / 45360.0 - x2 / 3991680.0)))
    return (_cos(x) - _sin(x) / x) / (x * x)


def rotate_wxyz(q: Sequence[float], v: Sequence[float]) -> Vec3:
    """q ⊗ v ⊗ q* for a unit q = (w, x, y, z): the body vector v expressed in the parent frame.

    Takes any 4-sequence, so plain tuples need no Quaternion; ``Quaternion.rotate`` is this.
    """
    w, x, y, z = q
    vx, vy, vz = v[0], v[1], v[2]
    # t = 2 (q_v × v);  v' = v + w t + q_v × t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + y * tz - z * ty,
        vy + w * ty + z * tx - x * tz,
        vz + w * tz + x * ty - y * tx,
    )


def hamilton_product(
    a0: float, a1: float, a2: float, a3: float, b0: float, b1: float, b2: float, b3: float
) -> tuple[float, float, float, float]:
    """a ⊗ b on flat floats (w-first): the one quaternion product of the project. Quaternion,
    DualQuaternion and the compiled control kernels (companion.control.kernels) all use it."""
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


def quat_from_rotation_matrix(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> tuple[float, float, float, float]:
    """The unit quaternion (w ≥ 0) of a proper rotation matrix R[i][j] on flat floats: Shepperd's
    method (largest diagonal pivot), accurate for every angle incl. π. Quaternion.from_rotation_matrix
    and the compiled geometric kernel (companion.control.kernels) use it."""
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        w = 0.25 * s
        x = (r21 - r12) / s
        y = (r02 - r20) / s
        z = (r10 - r01) / s
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        w = (r21 - r12) / s
        x = 0.25 * s
        y = (r01 + r10) / s
        z = (r02 + r20) / s
    elif r11 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r11 - r00 - r22, 0.0))
        w = (r02 - r20) / s
        x = (r01 + r10) / s
        y = 0.25 * s
        z = (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + r22 - r00 - r11, 0.0))
        w = (r10 - r01) / s
        x = (r02 + r20) / s
        y = (r12 + r21) / s
        z = 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:
        raise ValueError("cannot normalise a zero quaternion")
    w, x, y, z = w / n, x / n, y / n, z / n
    return (w, x, y, z) if w >= 0.0 else (-w, -x, -y, -z)


class Quaternion(tuple[float, float, float, float]):
    """A quaternion (w, x, y, z), Hamilton product. Immutable."""

    __slots__ = ()
    # numpy scalars and arrays defer to our operators (np.float64(2) * q is a Quaternion, and
    # ndarray * q raises instead of silently broadcasting over the 4 components)
    __array_ufunc__ = None

    def __getnewargs__(self) -> tuple[float, float, float, float]:  # pickle / copy
        return (self[0], self[1], self[2], self[3])

    def __new__(cls, w: float = 1.0, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Quaternion:
        return _new(cls, (float(w), float(x), float(y), float(z)))

    # -- accessors --------------------------------------------------------------------------
    @property
    def w(self) -> float:
        return self[0]

    @property
    def x(self) -> float:
        return self[1]

    @property
    def y(self) -> float:
        return self[2]

    @property
    def z(self) -> float:
        return self[3]

    @property
    def vec(self) -> Vec3:
        """The vector part (x, y, z)."""
        return (self[1], self[2], self[3])

    def as_tuple(self) -> tuple[float, float, float, float]:
        """(w, x, y, z) as a plain tuple."""
        return (self[0], self[1], self[2], self[3])

    def __repr__(self) -> str:
        return f"Quaternion({self[0]!r}, {self[1]!r}, {self[2]!r}, {self[3]!r})"

    # -- constructors -----------------------------------------------------------------------
    @classmethod
    def identity(cls) -> Quaternion:
        return _new(cls, (1.0, 0.0, 0.0, 0.0))

    @classmethod
    def zero(cls) -> Quaternion:
        return _new(cls, (0.0, 0.0, 0.0, 0.0))

    @classmethod
    def from_seq(cls, q: Sequence[float]) -> Quaternion:
        """From any 4-sequence in w-first order."""
        w, x, y, z = q
        return cls(w, x, y, z)

    @classmethod
    def from_vector(cls, v: Sequence[float]) -> Quaternion:
        """The pure quaternion (0, v)."""
        return _new(cls, (0.0, float(v[0]), float(v[1]), float(v[2])))

    @classmethod
    def from_axis_angle(cls, axis: Sequence[float], angle_rad: float) -> Quaternion:
        """Rotation by `angle_rad` about `axis` (any non-zero length; right-hand rule)."""
        ax, ay, az = float(axis[0]), float(axis[1]), float(axis[2])
        n = _hypot(ax, ay, az)
        if n == 0.0:
            if angle_rad == 0.0:
                return cls.identity()
            raise ValueError("from_axis_angle: zero axis with a non-zero angle")
        h = 0.5 * float(angle_rad)
        s = _sin(h) / n
        return _new(cls, (_cos(h), ax * s, ay * s, az * s))

    @classmethod
    def from_rotation_vector(cls, rotvec: Sequence[float]) -> Quaternion:
        """exp of half the rotation vector θ·n: rotation by |θ| about θ/|θ|."""
        return cls.from_vector((0.5 * rotvec[0], 0.5 * rotvec[1], 0.5 * rotvec[2])).exp()

    @classmethod
    def from_rotation_matrix(cls, R: MatrixLike) -> Quaternion:
        """From a proper 3x3 rotation matrix (nested sequences or a numpy array, R[i][j]).

        Shepperd's method (largest diagonal pivot), so it is accurate for every angle incl. π.
        The result has w ≥ 0.
        """
        return _new(cls, quat_from_rotation_matrix(
            float(R[0][0]), float(R[0][1]), float(R[0][2]),
            float(R[1][0]), float(R[1][1]), float(R[1][2]),
            float(R[2][0]), float(R[2][1]), float(R[2][2]),
        ))

    @classmethod
    def from_euler_zyx(cls, roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quaternion:
        """Aerospace ZYX (yaw, then pitch, then roll about the moved axes):
        q = q_z(yaw) ⊗ q_y(pitch) ⊗ q_x(roll)."""
        cr, sr = _cos(0.5 * roll_rad), _sin(0.5 * roll_rad)
        cp, sp = _cos(0.5 * pitch_rad), _sin(0.5 * pitch_rad)
        cy, sy = _cos(0.5 * yaw_rad), _sin(0.5 * yaw_rad)
        return _new(
            cls,
            (
                cy * cp * cr + sy * sp * sr,
                cy * cp * sr - sy * sp * cr,
                cy * sp * cr + sy * cp * sr,
                sy * cp * cr - cy * sp * sr,
            ),
        )

    @classmethod
    def from_two_vectors(cls, a: Sequence[float], b: Sequence[float]) -> Quaternion:
        """The shortest-arc rotation taking the direction of `a` onto the direction of `b`.

        Robust for parallel (→ identity) and antiparallel vectors (→ a half turn about an axis
        perpendicular to `a`). Raises ValueError for a zero vector.
        """
        ax, ay, az = float(a[0]), float(a[1]), float(a[2])
        bx, by, bz = float(b[0]), float(b[1]), float(b[2])
        na = _hypot(ax, ay, az)
        nb = _hypot(bx, by, bz)
        if na == 0.0 or nb == 0.0:
            raise ValueError("from_two_vectors: zero-length vector")
        ax, ay, az = ax / na, ay / na, az / na
        bx, by, bz = bx / nb, by / nb, bz / nb
        if ax * bx + ay * by + az * bz >= 0.0:
            w = 1.0 + ax * bx + ay * by + az * bz
            cx = ay * bz - az * by
            cy = az * bx - ax * bz
            cz = ax * by - ay * bx
        else:
            # pointing apart, 1 + a·b and a × b both cancel as b nears −a (a 1e-6 rad miss at
            # 1e-6 from antiparallel, found by test_from_two_vectors): from s = a + b instead,
            # computed without loss there, 1 + a·b = |s|²/2 and a × b = a × s
            sx, sy, sz = ax + bx, ay + by, az + bz
            w = 0.5 * (sx * sx + sy * sy + sz * sz)
            cx = ay * sz - az * sy
            cy = az * sx - ax * sz
            cz = ax * sy - ay * sx
        n = _sqrt(w * w + cx * cx + cy * cy + cz * cz)
        if n < 1e-150:
            # antiparallel (b = −a to the last bit): half turn about any axis perpendicular to a
            # (cross with the basis vector least aligned with a)
            if abs(ax) <= abs(ay) and abs(ax) <= abs(az):
                px, py, pz = 0.0, -az, ay  # e_x × a
            elif abs(ay) <= abs(az):
                px, py, pz = az, 0.0, -ax  # e_y × a
            else:
                px, py, pz = -ay, ax, 0.0  # e_z × a
            m = _hypot(px, py, pz)
            return _new(cls, (0.0, px / m, py / m, pz / m))
        return _new(cls, (w / n, cx / n, cy / n, cz / n))

    # -- algebra ----------------------------------------------------------------------------
    def __mul__(self, other: object) -> Quaternion:
        if isinstance(other, Quaternion):
            a0, a1, a2, a3 = self
            b0, b1, b2, b3 = other
            return _new(Quaternion, hamilton_product(a0, a1, a2, a3, b0, b1, b2, b3))
        if isinstance(other, _SCALAR):
            s = float(other)
            return _new(Quaternion, (self[0] * s, self[1] * s, self[2] * s, self[3] * s))
        return NotImplemented

    def __rmul__(self, other: object) -> Quaternion:
        if isinstance(other, _SCALAR):
            s = float(other)
            return _new(Quaternion, (self[0] * s, self[1] * s, self[2] * s, self[3] * s))
        return NotImplemented

    def __truediv__(self, other: object) -> Quaternion:
        if isinstance(other, _SCALAR):
            s = 1.0 / float(other)
            return _new(Quaternion, (self[0] * s, self[1] * s, self[2] * s, self[3] * s))
        return NotImplemented

    def __add__(self, other: object) -> Quaternion:
        if isinstance(other, Quaternion):
            return _new(
                Quaternion, (self[0] + other[0], self[1] + other[1], self[2] + other[2], self[3] + other[3])
            )
        return NotImplemented

    def __sub__(self, other: object) -> Quaternion:
        if isinstance(other, Quaternion):
            return _new(
                Quaternion, (self[0] - other[0], self[1] - other[1], self[2] - other[2], self[3] - other[3])
            )
        return NotImplemented

    def __neg__(self) -> Quaternion:
        return _new(Quaternion, (-self[0], -self[1], -self[2], -self[3]))

    def __pos__(self) -> Quaternion:
        return self

    def conj(self) -> Quaternion:
        return _new(Quaternion, (self[0], -self[1], -self[2], -self[3]))

    def dot(self, other: Sequence[float]) -> float:
        """4D inner product."""
        return self[0] * other[0] + self[1] * other[1] + self[2] * other[2] + self[3] * other[3]

    def norm(self) -> float:
        w, x, y, z = self
        return _sqrt(w * w + x * x + y * y + z * z)

    def normalized(self) -> Quaternion:
        w, x, y, z = self
        n = _sqrt(w * w + x * x + y * y + z * z)
        if n == 0.0:
            raise ValueError("cannot normalise a zero quaternion")
        return _new(Quaternion, (w / n, x / n, y / n, z / n))

    def inverse(self) -> Quaternion:
        w, x, y, z = self
        n2 = w * w + x * x + y * y + z * z
        if n2 == 0.0:
            raise ValueError("cannot invert a zero quaternion")
        return _new(Quaternion, (w / n2, -x / n2, -y / n2, -z / n2))

    def canonical(self) -> Quaternion:
        """The same rotation with w ≥ 0 (the shorter way round)."""
        return self if self[0] >= 0.0 else -self

    # the method is the module function itself (no wrapper call on this hot path)
    rotate = rotate_wxyz

    def rotate_inverse(self, v: Sequence[float]) -> Vec3:
        """q* ⊗ v ⊗ q for a unit q: a parent-frame vector expressed in the body frame."""
        return self.conj().rotate(v)

    def to_rotation_matrix(self) -> Matrix3:
        """The 3x3 rotation matrix as nested tuples (rows), for a unit quaternion."""
        w, x, y, z = self
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz = x * y, x * z, y * z
        wx, wy, wz = w * x, w * y, w * z
        return (
            (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)),
            (2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)),
            (2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)),
        )

    def to_euler_zyx(self) -> Vec3:
        """(roll_rad, pitch_rad, yaw_rad) of the ZYX convention (see from_euler_zyx).

        pitch ∈ [−π/2, π/2]; at gimbal lock (|pitch| = π/2) roll is set to 0.
        """
        w, x, y, z = self
        sp = 2.0 * (w * y - z * x)
        if sp >= 1.0 - 1e-12 or sp <= -1.0 + 1e-12:
            pitch = math.copysign(0.5 * math.pi, sp)
            # only yaw ∓ roll is defined there (= 2 atan2(z, w)); choose roll = 0
            yaw = 2.0 * _atan2(z, w)
            yaw = math.remainder(yaw, 2.0 * math.pi)
            return (0.0, pitch, yaw)
        roll = _atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = math.asin(sp)
        yaw = _atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return (roll, pitch, yaw)

    def to_axis_angle(self) -> tuple[Vec3, float]:
        """(unit axis, angle_rad) with angle ∈ [0, π] (q and −q give the same answer).

        For the identity the axis is (1, 0, 0) and the angle 0.
        """
        w, x, y, z = self.canonical().normalized()
        s = _hypot(x, y, z)
        if s == 0.0:
            return ((1.0, 0.0, 0.0), 0.0)
        return ((x / s, y / s, z / s), 2.0 * _atan2(s, w))

    def to_rotation_vector(self) -> Vec3:
        """θ·n with θ ∈ [0, π] (shortest way round)."""
        (nx, ny, nz), th = self.to_axis_angle()
        return (nx * th, ny * th, nz * th)

    def log(self) -> Quaternion:
        """Natural log: (ln|q|, n·atan2(|v|, w)). For a unit q = (cos φ, n sin φ) this is the pure
        quaternion (0, φ n), φ = half the rotation angle. exp(log(q)) == q for every q ≠ 0 (no
        hemisphere flip: call canonical() first for the shortest-way-round log)."""
        w, x, y, z = self
        s = _hypot(x, y, z)
        n = _hypot(w, s)
        if n == 0.0:
            raise ValueError("log of a zero quaternion")
        if s == 0.0:
            # real quaternion: log(−|q|) = ln|q| + π n for any unit n; we pick n = x
            return _new(Quaternion, (math.log(n), 0.0 if w > 0.0 else math.pi, 0.0, 0.0))
        f = _atan2(s, w) / s
        return _new(Quaternion, (math.log(n), x * f, y * f, z * f))

    def exp(self) -> Quaternion:
        """exp(a + v) = e^a (cos|v|, sin|v| v/|v|), exact near |v| = 0."""
        a, x, y, z = self
        th = _hypot(x, y, z)
        e = math.exp(a) if a != 0.0 else 1.0
        f = e * _sinc(th)
        return _new(Quaternion, (e * _cos(th), x * f, y * f, z * f))

    def angle_to(self, other: Quaternion) -> float:
        """Rotation angle (rad, ∈ [0, π]) of self* ⊗ other."""
        d = abs(self.dot(other)) / (self.norm() * other.norm())
        return 2.0 * math.acos(min(1.0, d))


_QZERO = Quaternion(0.0, 0.0, 0.0, 0.0)


