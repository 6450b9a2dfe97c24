"""The plant's own plain types: 3-vectors and w-first quaternions as tuples of floats.

The same shapes as the companion's state types (ENU/FLU, Hamilton, w-first, SI units), defined
here so that the physics depends on nothing outside `sitl_sim.plant`; the shell converts plant
states to companion types.
"""

from __future__ import annotations

Vec3 = tuple[float, float, float]
QuatWXYZ = tuple[float, float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)
IDENTITY_Q: QuatWXYZ = (1.0, 0.0, 0.0, 0.0)
