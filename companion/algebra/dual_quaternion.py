"""Dual quaternions r + ε d over plain floats (conventions in companion.algebra.quaternion).

A unit dual quaternion ``q̂ = r + ε ½ t ⊗ r`` is the pose whose rotation is ``r`` and whose
translation ``t`` is expressed in the parent frame; ``transform_point(p) = R p + t``.
``DualQuaternion`` is the 8-tuple (real w, x, y, z, dual w, x, y, z); its ``+``, ``-`` and
``*`` are the algebra's, not the tuple's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.algebra.quaternion import (
    _QZERO,
    _SCALAR,
    MatrixLike,
    Quaternion,
    Vec3,
    _dsinc_over_x,
    _new,
    _sinc,
    hamilton_product,
)

_hypot = math.hypot
_sqrt = math.sqrt
_sin = math.sin
_cos = math.cos
_atan2 = math.atan2


class DualQuaternion(tuple[float, float, float, float, float, float, float, float]):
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
        r0, r1, r2, r3, d0, d1, d2, d3 = self
        return (r0, r1, r2, r3, d0, d1, d2, d3)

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
    def __mul__(self, other: object) -> DualQuaternion:
        if isinstance(other, DualQuaternion):
            a0, a1, a2, a3, a4, a5, a6, a7 = self
            b0, b1, b2, b3, b4, b5, b6, b7 = other
            # real = ar br ; dual = ar bd + ad br
            r0, r1, r2, r3 = hamilton_product(a0, a1, a2, a3, b0, b1, b2, b3)
            p0, p1, p2, p3 = hamilton_product(a0, a1, a2, a3, b4, b5, b6, b7)
            s0, s1, s2, s3 = hamilton_product(a4, a5, a6, a7, b0, b1, b2, b3)
            return _new(DualQuaternion, (r0, r1, r2, r3, p0 + s0, p1 + s1, p2 + s2, p3 + s3))
        if isinstance(other, _SCALAR):
            s = float(other)
            return _new(DualQuaternion, tuple(a * s for a in self))
        return NotImplemented

    def __rmul__(self, other: object) -> DualQuaternion:
        if isinstance(other, _SCALAR):
            s = float(other)
            return _new(DualQuaternion, tuple(a * s for a in self))
        return NotImplemented

    def __add__(self, other: object) -> DualQuaternion:
        if isinstance(other, DualQuaternion):
            return _new(DualQuaternion, tuple(a + b for a, b in zip(self, other)))
        return NotImplemented

    def __sub__(self, other: object) -> DualQuaternion:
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
    def from_matrix(cls, M: MatrixLike) -> DualQuaternion:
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


