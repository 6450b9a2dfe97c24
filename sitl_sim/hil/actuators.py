"""HIL_ACTUATOR_CONTROLS → rotor commands of our plant (pure).

PX4's quad-X outputs (CA_ROTORn, n = 1..4: front-right CCW, rear-left CCW, front-left CW,
rear-right CW) arrive as controls[0..3] in [0, 1]. The plant's rotors i = 0..3 are laid out and
spun the same way (sitl_sim.plant.physics: _ROTOR_XY_SIGN, ROTOR_SPIN), so the map is the
identity, kept explicit in `PX4_TO_PLANT` so that a plant with another numbering changes one line.
The rotor model is the plant's: thrust = u · max_thrust_per_rotor_n through the motor lag, linear
in u as PX4's THR_MDL_FAC = 0 assumes. Disarmed (mode bit 128 clear) → all motors off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["MODE_FLAG_ARMED", "PX4_TO_PLANT", "rotor_commands"]

MODE_FLAG_ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED in HIL_ACTUATOR_CONTROLS.mode
PX4_TO_PLANT = (0, 1, 2, 3)  # plant rotor index of PX4 output 0..3


def rotor_commands(controls: Sequence[float], mode: int) -> tuple[float, float, float, float]:
    """Plant rotor commands 0..1 from PX4's controls (NaN or out of range → clamped, NaN → 0)."""
    if not mode & MODE_FLAG_ARMED or len(controls) < 4:
        return (0.0, 0.0, 0.0, 0.0)
    out = [0.0, 0.0, 0.0, 0.0]
    for i_px4, i_plant in enumerate(PX4_TO_PLANT):
        u = float(controls[i_px4])
        out[i_plant] = 0.0 if not math.isfinite(u) else min(1.0, max(0.0, u))
    return (out[0], out[1], out[2], out[3])
