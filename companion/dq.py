"""Quaternions and dual quaternions: small immutable value types over plain floats.

Conventions (docs/conventions.md): Hamilton product, w-first order (w, x, y, z), a unit
quaternion ``q`` rotates a body vector into the parent (inertial) frame as ``q ⊗ v ⊗ q*``.
A unit dual quaternion ``q̂ = r + ε ½ t ⊗ r`` is the pose whose rotation is ``r`` and whose
translation ``t`` is expressed in the parent frame; ``transform_point(p) = R p + t``.

Twists (after Wang 2013, the paper's ``eq:qdot``/``eq:twist``): ``q̂̇ = ½ q̂ ⊗ ξ̂ᵇ`` with the
BODY twist ``ξ̂ᵇ = ωᵇ + ε vᵇ``, where ``ωᵇ`` is the angular velocity in body axes and
``vᵇ = Rᵀ Ṫ`` is the velocity of the body origin expressed in body axes. In the paper's
notation ``Tᵇ = Rᵀ T`` (position in body axes) and ``vᵇ = Ṫᵇ + ωᵇ × Tᵇ``. The spatial twist is
``ξ̂ˢ = Ad_q̂ ξ̂ᵇ = ω + ε (Ṫ + T × ω)`` with ``q̂̇ = ½ ξ̂ˢ ⊗ q̂``.

Both types subclass ``tuple`` (fast construction, unpacking and immutability):
``Quaternion`` is the 4-tuple (w, x, y, z); ``DualQuaternion`` is the 8-tuple
(real w, x, y, z, dual w, x, y, z). Their ``+``, ``-`` and ``*`` are the algebra's, not the
tuple's. Vectors are plain 3-tuples of floats. Only stdlib here: no numpy, no I/O.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

Vec3 = tuple[float, float, float]
Matrix3 = tuple[Vec3, Vec3, Vec3]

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


class Quaternion(tuple):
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
    def from_rotation_matrix(cls, R: Any) -> Quaternion:
        """From a proper 3x3 rotation matrix (nested sequences or a numpy array, R[i][j]).

        Shepperd's method (largest diagonal pivot), so it is accurate for every angle incl. π.
        The result has w ≥ 0.
        """
        r00, r01, r02 = float(R[0][0]), float(R[0][1]), float(R[0][2])
        r10, r11, r12 = float(R[1][0]), float(R[1][1]), float(R[1][2])
        r20, r21, r22 = float(R[2][0]), float(R[2][1]), float(R[2][2])
        tr = r00 + r11 + r22
        if tr >= r00 and tr >= r11 and tr >= r22:
            s = 2.0 * _sqrt(max(1.0 + tr, 0.0))
            w = 0.25 * s
            x = (r21 - r12) / s
            y = (r02 - r20) / s
            z = (r10 - r01) / s
        elif r00 >= r11 and r00 >= r22:
            s = 2.0 * _sqrt(max(1.0 + r00 - r11 - r22, 0.0))
            w = (r21 - r12) / s
            x = 0.25 * s
            y = (r01 + r10) / s
            z = (r02 + r20) / s
        elif r11 >= r22:
            s = 2.0 * _sqrt(max(1.0 + r11 - r00 - r22, 0.0))
            w = (r02 - r20) / s
            x = (r01 + r10) / s
            y = 0.25 * s
            z = (r12 + r21) / s
        else:
            s = 2.0 * _sqrt(max(1.0 + r22 - r00 - r11, 0.0))
            w = (r10 - r01) / s
            x = (r02 + r20) / s
            y = (r12 + r21) / s
            z = 0.25 * s
        q = _new(cls, (w, x, y, z)).normalized()
        return q if q[0] >= 0.0 else -q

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
        w = 1.0 + ax * bx + ay * by + az * bz
        cx = ay * bz - az * by
        cy = az * bx - ax * bz
        cz = ax * by - ay * bx
        if w < 1e-12:
            # antiparallel: half turn about any axis perpendicular to a (cross with the basis
            # vector least aligned with a)
            if abs(ax) <= abs(ay) and abs(ax) <= abs(az):
                px, py, pz = 0.0, -az, ay  # e_x × a
            elif abs(ay) <= abs(az):
                px, py, pz = az, 0.0, -ax  # e_y × a
            else:
                px, py, pz = -ay, ax, 0.0  # e_z × a
            n = _hypot(px, py, pz)
            return _new(cls, (0.0, px / n, py / n, pz / n))
        n = _sqrt(w * w + cx * cx + cy * cy + cz * cz)
        return _new(cls, (w / n, cx / n, cy / n, cz / n))

    # -- algebra ----------------------------------------------------------------------------
    def __mul__(self, other: Any) -> Quaternion:  # type: ignore[override]
        if isinstance(other, Quaternion):
            a0, a1, a2, a3 = self
            b0, b1, b2, b3 = other
            return _new(
                Quaternion,
                (
                    a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                    a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                    a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                    a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
                ),
            )
        if isinstance(other, _SCALAR):
            s = float(other)
            return _new(Quaternion, (self[0] * s, self[1] * s, self[2] * s, self[3] * s))
        return NotImplemented

    def __rmul__(self, other: Any) -> Quaternion:  # type: ignore[override]
        if isinstance(other, _SCALAR):
            s = float(other)
            return _new(Quaternion, (self[0] * s, self[1] * s, self[2] * s, self[3] * s))
        return NotImplemented

    def __truediv__(self, other: Any) -> Quaternion:
        if isinstance(other, _SCALAR):
            s = 1.0 / float(other)
            return _new(Quaternion, (self[0] * s, self[1] * s, self[2] * s, self[3] * s))
        return NotImplemented

    def __add__(self, other: Any) -> Quaternion:  # type: ignore[override]
        if isinstance(other, Quaternion):
            return _new(
                Quaternion, (self[0] + other[0], self[1] + other[1], self[2] + other[2], self[3] + other[3])
            )
        return NotImplemented

    def __sub__(self, other: Any) -> Quaternion:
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

    def rotate(self, v: Sequence[float]) -> Vec3:
        """q ⊗ v ⊗ q* for a unit q: the body vector v expressed in the parent frame."""
        w, x, y, z = self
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


class DualQuaternion(tuple):
    """A dual quaternion r + ε d, stored as the 8-tuple (r.w, r.x, r.y, r.z, d.w, d.x, d.y, d.z).

    Construct with ``DualQuaternion(real, dual)`` from two Quaternions (or 4-sequences, w first).
    Immutable. ``*`` is the dual-quaternion product (or scaling by a float).
    """

    __slots__ = ()
    __array_ufunc__ = None

    def __getnewargs__(self) -> tuple[tuple[float, ...], tuple[float, ...]]:  # pickle / copy
        return (self[0:4], self[4:8])

    def __new__(
        cls, real: Sequence[float] = (1.0, 0.0, 0.0, 0.0), dual: Sequence[float] = _QZERO
    ) -> DualQuaternion:
        r0, r1, r2, r3 = real
        d0, d1, d2, d3 = dual
        return _new(
            cls,
            (float(r0), float(r1), float(r2), float(r3), float(d0), float(d1), float(d2), float(d3)),
        )

    # -- accessors --------------------------------------------------------------------------
    @property
    def real(self) -> Quaternion:
        return _new(Quaternion, self[0:4])

    @property
    def dual(self) -> Quaternion:
        return _new(Quaternion, self[4:8])

    @property
    def real_vec(self) -> Vec3:
        """Vector part of the real quaternion (e.g. ω of a twist, q_c of the load's pose)."""
        return (self[1], self[2], self[3])

    @property
    def dual_vec(self) -> Vec3:
        """Vector part of the dual quaternion (e.g. vᵇ of a twist, T_l of the load's pose)."""
        return (self[5], self[6], self[7])

    def as_tuple(self) -> tuple[float, float, float, float, float, float, float, float]:
        return tuple(self)  # type: ignore[return-value]

    def __repr__(self) -> str:
        return f"DualQuaternion({self.real!r}, {self.dual!r})"

    # -- constructors -----------------------------------------------------------------------
    @classmethod
    def identity(cls) -> DualQuaternion:
        return _new(cls, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))

    @classmethod
    def zero(cls) -> DualQuaternion:
        return _new(cls, (0.0,) * 8)

    @classmethod
    def from_seq(cls, v: Sequence[float]) -> DualQuaternion:
        """From any 8-sequence (real w, x, y, z, dual w, x, y, z)."""
        if len(v) != 8:
            raise ValueError("DualQuaternion.from_seq needs 8 numbers")
        return _new(cls, tuple(float(a) for a in v))

    @classmethod
    def from_rotation_translation(cls, q: Sequence[float], t: Sequence[float]) -> DualQuaternion:
        """The pose rotating by unit q then translating by t (t in the parent frame):
        r = q, d = ½ t ⊗ q, so transform_point(p) = R p + t."""
        q0, q1, q2, q3 = (float(a) for a in q)
        tx, ty, tz = 0.5 * float(t[0]), 0.5 * float(t[1]), 0.5 * float(t[2])
        return _new(
            cls,
            (
                q0,
                q1,
                q2,
                q3,
                -tx * q1 - ty * q2 - tz * q3,
                tx * q0 + ty * q3 - tz * q2,
                -tx * q3 + ty * q0 + tz * q1,
                tx * q2 - ty * q1 + tz * q0,
            ),
        )

    @classmethod
    def from_translation(cls, t: Sequence[float]) -> DualQuaternion:
        return cls.from_rotation_translation((1.0, 0.0, 0.0, 0.0), t)

    @classmethod
    def from_vectors(cls, real_vec: Sequence[float], dual_vec: Sequence[float]) -> DualQuaternion:
        """The dual vector quaternion [0, real_vec] + ε [0, dual_vec] (twists, wrenches, q̂_l)."""
        return _new(
            cls,
            (
                0.0,
                float(real_vec[0]),
                float(real_vec[1]),
                float(real_vec[2]),
                0.0,
                float(dual_vec[0]),
                float(dual_vec[1]),
                float(dual_vec[2]),
            ),
        )

    # -- algebra ----------------------------------------------------------------------------
    def __mul__(self, other: Any) -> DualQuaternion:  # type: ignore[override]
        if isinstance(other, DualQuaternion):
            a0, a1, a2, a3, a4, a5, a6, a7 = self
            b0, b1, b2, b3, b4, b5, b6, b7 = other
            # real = ar br ; dual = ar bd + ad br
            return _new(
                DualQuaternion,
                (
                    a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                    a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                    a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                    a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
                    a0 * b4 - a1 * b5 - a2 * b6 - a3 * b7 + a4 * b0 - a5 * b1 - a6 * b2 - a7 * b3,
                    a0 * b5 + a1 * b4 + a2 * b7 - a3 * b6 + a4 * b1 + a5 * b0 + a6 * b3 - a7 * b2,
                    a0 * b6 - a1 * b7 + a2 * b4 + a3 * b5 + a4 * b2 - a5 * b3 + a6 * b0 + a7 * b1,
                    a0 * b7 + a1 * b6 - a2 * b5 + a3 * b4 + a4 * b3 + a5 * b2 - a6 * b1 + a7 * b0,
                ),
            )
        if isinstance(other, _SCALAR):
            s = float(other)
            return _new(DualQuaternion, tuple(a * s for a in self))
        return NotImplemented

    def __rmul__(self, other: Any) -> DualQuaternion:  # type: ignore[override]
        if isinstance(other, _SCALAR):
            s = float(other)
            return _new(DualQuaternion, tuple(a * s for a in self))
        return NotImplemented

    def __add__(self, other: Any) -> DualQuaternion:  # type: ignore[override]
        if isinstance(other, DualQuaternion):
            return _new(DualQuaternion, tuple(a + b for a, b in zip(self, other)))
        return NotImplemented

    def __sub__(self, other: Any) -> DualQuaternion:
        if isinstance(other, DualQuaternion):
            return _new(DualQuaternion, tuple(a - b for a, b in zip(self, other)))
        return NotImplemented

    def __neg__(self) -> DualQuaternion:
        return _new(DualQuaternion, tuple(-a for a in self))

    def __pos__(self) -> DualQuaternion:
        return self

    def conj(self) -> DualQuaternion:
        """Quaternion conjugate of both parts: r* + ε d*  (so (a b)* = b* a*)."""
        r0, r1, r2, r3, d0, d1, d2, d3 = self
        return _new(DualQuaternion, (r0, -r1, -r2, -r3, d0, -d1, -d2, -d3))

    def norm(self) -> tuple[float, float]:
        """The dual-number norm (a, b) = |r| + ε (r·d)/|r|, so ‖q̂‖² = q̂ ⊗ q̂* = |r|² + ε 2 r·d."""
        r0, r1, r2, r3, d0, d1, d2, d3 = self
        nr = _sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
        if nr == 0.0:
            return (0.0, 0.0)
        return (nr, (r0 * d0 + r1 * d1 + r2 * d2 + r3 * d3) / nr)

    def is_unit(self, tol: float = 1e-9) -> bool:
        a, b = self.norm()
        return abs(a - 1.0) <= tol and abs(b) <= tol

    def normalized(self) -> DualQuaternion:
        """Divide by the dual-number norm: the result has |r| = 1 and r·d = 0."""
        r0, r1, r2, r3, d0, d1, d2, d3 = self
        n2 = r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3
        if n2 == 0.0:
            raise ValueError("cannot normalise a dual quaternion with zero real part")
        n = _sqrt(n2)
        k = (r0 * d0 + r1 * d1 + r2 * d2 + r3 * d3) / n2
        i = 1.0 / n
        return _new(
            DualQuaternion,
            (
                r0 * i,
                r1 * i,
                r2 * i,
                r3 * i,
                (d0 - r0 * k) * i,
                (d1 - r1 * k) * i,
                (d2 - r2 * k) * i,
                (d3 - r3 * k) * i,
            ),
        )

    def inverse(self) -> DualQuaternion:
        """q̂⁻¹ = q̂* / ‖q̂‖² (equals conj() for a unit dual quaternion)."""
        r0, r1, r2, r3, d0, d1, d2, d3 = self
        n2 = r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3
        if n2 == 0.0:
            raise ValueError("cannot invert a dual quaternion with zero real part")
        a = 1.0 / n2
        b = -2.0 * (r0 * d0 + r1 * d1 + r2 * d2 + r3 * d3) * a * a
        # (r* + ε d*)(a + ε b) = a r* + ε (b r* + a d*)
        return _new(
            DualQuaternion,
            (
                a * r0,
                -a * r1,
                -a * r2,
                -a * r3,
                b * r0 + a * d0,
                -(b * r1 + a * d1),
                -(b * r2 + a * d2),
                -(b * r3 + a * d3),
            ),
        )

    def canonical(self) -> DualQuaternion:
        """The same pose with real w ≥ 0."""
        return self if self[0] >= 0.0 else -self

    # -- poses ------------------------------------------------------------------------------
    def rotation(self) -> Quaternion:
        """The rotation (the real part) of a unit dual quaternion."""
        return _new(Quaternion, self[0:4])

    def translation(self) -> Vec3:
        """t = 2 d ⊗ r* (vector part) of a unit dual quaternion, in the parent frame."""
        r0, r1, r2, r3, d0, d1, d2, d3 = self
        return (
            2.0 * (-d0 * r1 + d1 * r0 - d2 * r3 + d3 * r2),
            2.0 * (-d0 * r2 + d1 * r3 + d2 * r0 - d3 * r1),
            2.0 * (-d0 * r3 - d1 * r2 + d2 * r1 + d3 * r0),
        )

    def translation_body(self) -> Vec3:
        """Tᵇ = 2 r* ⊗ d = Rᵀ t: the translation expressed in the child (body) frame
        (Wang 2013 writes the same pose as r + ε ½ r ⊗ Tᵇ)."""
        r0, r1, r2, r3, d0, d1, d2, d3 = self
        return (
            2.0 * (r0 * d1 - r1 * d0 - r2 * d3 + r3 * d2),
            2.0 * (r0 * d2 + r1 * d3 - r2 * d0 - r3 * d1),
            2.0 * (r0 * d3 - r1 * d2 + r2 * d1 - r3 * d0),
        )

    def transform_point(self, p: Sequence[float]) -> Vec3:
        """R p + t for a unit dual quaternion."""
        w, x, y, z, d0, d1, d2, d3 = self
        px, py, pz = p
        ux = 2.0 * (y * pz - z * py)
        uy = 2.0 * (z * px - x * pz)
        uz = 2.0 * (x * py - y * px)
        return (
            px + w * ux + y * uz - z * uy + 2.0 * (-d0 * x + d1 * w - d2 * z + d3 * y),
            py + w * uy + z * ux - x * uz + 2.0 * (-d0 * y + d1 * z + d2 * w - d3 * x),
            pz + w * uz + x * uy - y * ux + 2.0 * (-d0 * z - d1 * y + d2 * x + d3 * w),
        )

    def transform_vector(self, v: Sequence[float]) -> Vec3:
        """R v (a free vector: no translation)."""
        return self.rotation().rotate(v)

    def to_matrix(self) -> tuple[tuple[float, float, float, float], ...]:
        """The 4x4 homogeneous matrix [[R, t], [0, 1]] as nested tuples (rows)."""
        R = self.rotation().to_rotation_matrix()
        t = self.translation()
        return (
            (R[0][0], R[0][1], R[0][2], t[0]),
            (R[1][0], R[1][1], R[1][2], t[1]),
            (R[2][0], R[2][1], R[2][2], t[2]),
            (0.0, 0.0, 0.0, 1.0),
        )

    @classmethod
    def from_matrix(cls, M: Any) -> DualQuaternion:
        """From a 4x4 homogeneous matrix (nested sequences or numpy, M[i][j])."""
        R = ((M[0][0], M[0][1], M[0][2]), (M[1][0], M[1][1], M[1][2]), (M[2][0], M[2][1], M[2][2]))
        return cls.from_rotation_translation(Quaternion.from_rotation_matrix(R), (M[0][3], M[1][3], M[2][3]))

    def adjoint(self, r: DualQuaternion) -> DualQuaternion:
        """Ad_q̂ r̂ = q̂ ⊗ r̂ ⊗ q̂* for a UNIT q̂ = (R, t).

        For a twist r̂ = ω + ε v this is Rω + ε (R v + t × R ω): the same twist expressed in the
        parent frame (scalar parts, if any, are unchanged). Computed in closed form (the
        sandwich product gives the same numbers for a unit q̂; use ``q * r * q.conj()`` for a
        non-unit one).
        """
        w, x, y, z, d0, d1, d2, d3 = self
        s0, ax, ay, az, s1, bx, by, bz = r
        # translation t = 2 d ⊗ r*
        tx = 2.0 * (-d0 * x + d1 * w - d2 * z + d3 * y)
        ty = 2.0 * (-d0 * y + d1 * z + d2 * w - d3 * x)
        tz = 2.0 * (-d0 * z - d1 * y + d2 * x + d3 * w)
        # R a
        ux = 2.0 * (y * az - z * ay)
        uy = 2.0 * (z * ax - x * az)
        uz = 2.0 * (x * ay - y * ax)
        Rax = ax + w * ux + y * uz - z * uy
        Ray = ay + w * uy + z * ux - x * uz
        Raz = az + w * uz + x * uy - y * ux
        # R b
        ux = 2.0 * (y * bz - z * by)
        uy = 2.0 * (z * bx - x * bz)
        uz = 2.0 * (x * by - y * bx)
        return _new(
            DualQuaternion,
            (
                s0,
                Rax,
                Ray,
                Raz,
                s1,
                bx + w * ux + y * uz - z * uy + ty * Raz - tz * Ray,
                by + w * uy + z * ux - x * uz + tz * Rax - tx * Raz,
                bz + w * uz + x * uy - y * ux + tx * Ray - ty * Rax,
            ),
        )

    # -- log / exp --------------------------------------------------------------------------
    def log(self) -> DualQuaternion:
        """The screw logarithm of the pose, the shortest way round: exp(log(q̂)) == q̂.canonical().

        q̂ and −q̂ are the same pose; the log is taken of the one with real w ≥ 0, so the
        rotation angle is ≤ π and the result is well conditioned everywhere (no blow-up next
        to the 2π turn r = −1). For a unit q̂ the result is the dual vector ½ θ n + ε ½ s: θ n
        the rotation vector, s the screw's translational part (s = t for a pure translation,
        s ≠ t in general — see log_decoupled for the paper's ln). Exact near zero rotation and
        near π. A non-unit q̂ gets the dual-number log of its norm in the scalar parts.
        """
        r0, r1, r2, r3, d0, d1, d2, d3 = self
        n2 = r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3
        if n2 == 0.0:
            raise ValueError("log of a dual quaternion with zero real part")
        na, nb = self.norm()
        if abs(na - 1.0) > 1e-12 or abs(nb) > 1e-12:
            u = self.normalized()
            lg = u.log()
            return _new(DualQuaternion, (math.log(na), lg[1], lg[2], lg[3], nb / na, lg[5], lg[6], lg[7]))
        s = _hypot(r1, r2, r3)
        if r0 < 0.0:  # the same pose with w ≥ 0: rotation angle ≤ π, well conditioned
            r0, r1, r2, r3, d0, d1, d2, d3 = -r0, -r1, -r2, -r3, -d0, -d1, -d2, -d3
        if s == 0.0:
            return _new(DualQuaternion, (0.0, 0.0, 0.0, 0.0, 0.0, d1, d2, d3))
        # r = (cos φ, sin φ n) with s = sin φ; log = a + ε b, a = φ n. From exp:
        #   d0 = −sin φ (b·n),  d·n = cos φ (b·n),  d⊥ = (sin φ / φ) b⊥
        # so b·n = cos φ (d·n) − sin φ d0 is well conditioned for every φ, and only b⊥ needs a
        # division (by sin φ / φ ≥ 2/π, since φ ≤ π/2 after the hemisphere flip).
        phi = _atan2(s, r0)  # half the rotation angle, ∈ [0, π/2]
        nx, ny, nz = r1 / s, r2 / s, r3 / s
        dn = d1 * nx + d2 * ny + d3 * nz
        bpar = r0 * dn - s * d0
        isc = phi / s
        return _new(
            DualQuaternion,
            (
                0.0,
                phi * nx,
                phi * ny,
                phi * nz,
                0.0,
                (d1 - dn * nx) * isc + bpar * nx,
                (d2 - dn * ny) * isc + bpar * ny,
                (d3 - dn * nz) * isc + bpar * nz,
            ),
        )

    def exp(self) -> DualQuaternion:
        """exp of a dual quaternion (the screw motion for a dual vector): exact, smooth at 0."""
        s0, ax, ay, az, s1, bx, by, bz = self
        th = _hypot(ax, ay, az)
        sc = _sinc(th)
        adotb = ax * bx + ay * by + az * bz
        c = _dsinc_over_x(th) * adotb
        e0, e1, e2, e3 = _cos(th), sc * ax, sc * ay, sc * az
        f0 = -sc * adotb
        f1 = sc * bx + c * ax
        f2 = sc * by + c * ay
        f3 = sc * bz + c * az
        if s0 != 0.0 or s1 != 0.0:
            # scalar parts commute: exp(s0 + ε s1) = e^s0 (1 + ε s1)
            k = math.exp(s0)
            ks = k * s1
            return _new(
                DualQuaternion,
                (
                    k * e0,
                    k * e1,
                    k * e2,
                    k * e3,
                    k * f0 + ks * e0,
                    k * f1 + ks * e1,
                    k * f2 + ks * e2,
                    k * f3 + ks * e3,
                ),
            )
        return _new(DualQuaternion, (e0, e1, e2, e3, f0, f1, f2, f3))

    def log_decoupled(self) -> DualQuaternion:
        """The paper's / Wang 2013's 'ln': ln q̂ = ½(θ n + ε Tᵇ), with θ n the rotation vector
        (no hemisphere flip) and Tᵇ = Rᵀ t the translation in body axes (q̂ = r + ε ½ r ⊗ Tᵇ).
        Not the inverse of exp (unless the rotation is zero); it is what the paper's control
        law `eq:control zero` feeds back as 2 ln q̂_e = θ + ε Tᵇ."""
        lr = self.rotation().log()
        tb = self.translation_body()
        return _new(DualQuaternion, (0.0, lr[1], lr[2], lr[3], 0.0, 0.5 * tb[0], 0.5 * tb[1], 0.5 * tb[2]))

    def power(self, s: float) -> DualQuaternion:
        """q̂^s = exp(s log q̂) (screw interpolation ScLERP from the identity)."""
        return (self.log() * float(s)).exp()


# -- twist kinematics and errors ------------------------------------------------------------
def body_twist(
    quat: Sequence[float], omega_body: Sequence[float], vel_parent: Sequence[float]
) -> DualQuaternion:
    """The body twist ξ̂ᵇ = ωᵇ + ε Rᵀ Ṫ from the angular velocity in body axes and the
    velocity of the body origin in the parent frame."""
    q = quat if isinstance(quat, Quaternion) else Quaternion.from_seq(quat)
    vb = q.rotate_inverse(vel_parent)
    return DualQuaternion.from_vectors(omega_body, vb)


def twist_velocity_parent(q: DualQuaternion, xi_body: DualQuaternion) -> Vec3:
    """Ṫ = R vᵇ: the body origin's velocity in the parent frame from a body twist."""
    return q.rotation().rotate(xi_body.dual_vec)


def dq_derivative(q: DualQuaternion, xi_body: DualQuaternion) -> DualQuaternion:
    """q̂̇ = ½ q̂ ⊗ ξ̂ᵇ (paper's eq:qdot)."""
    return (q * xi_body) * 0.5


def integrate_body_twist(q: DualQuaternion, xi: DualQuaternion, dt: float) -> DualQuaternion:
    """Advance q̂ by a body twist ξ̂ᵇ held constant over dt: q̂ ⊗ exp(½ ξ̂ᵇ dt).

    Exact for a constant body twist (a screw motion) and the result stays a unit dual
    quaternion (up to rounding; it is re-normalised)."""
    h = 0.5 * float(dt)
    step = _new(DualQuaternion, tuple(a * h for a in xi)).exp()
    return (q * step).normalized()


def integrate_spatial_twist(q: DualQuaternion, xi_spatial: DualQuaternion, dt: float) -> DualQuaternion:
    """Advance q̂ by a spatial twist ξ̂ˢ held constant over dt: exp(½ ξ̂ˢ dt) ⊗ q̂."""
    h = 0.5 * float(dt)
    step = _new(DualQuaternion, tuple(a * h for a in xi_spatial)).exp()
    return (step * q).normalized()


def pose_error(q: DualQuaternion, q_d: DualQuaternion) -> DualQuaternion:
    """q̂_e = q̂_d* ⊗ q̂ (paper's eq:q_e): the pose of the body in the desired body frame."""
    return q_d.conj() * q


def twist_error(xi: DualQuaternion, xi_d: DualQuaternion, q_e: DualQuaternion) -> DualQuaternion:
    """ξ̂_e = ξ̂ − Ad_{q̂_e*} ξ̂_d (paper's eq:xi_e): the desired body twist moved into the
    current body frame, subtracted from the body twist."""
    return xi - q_e.conj().adjoint(xi_d)


__all__ = [
    "DualQuaternion",
    "Matrix3",
    "Quaternion",
    "Vec3",
    "body_twist",
    "dq_derivative",
    "integrate_body_twist",
    "integrate_spatial_twist",
    "pose_error",
    "twist_error",
    "twist_velocity_parent",
]
