"""The controller contract: every controller, dual-quaternion or geometric, slack or taut.

A controller is constructed with nominal `CargoParams` and its gains, keeps whatever internal
state it needs (none for the paper's laws), and maps a measured `CargoState` and a `Reference`
to a `Command` carrying both outputs: attitude setpoint + collective thrust (for an autopilot)
and body torque (for the paper's torque-level simulations). `tests/test_controller_contract.py`
runs every implementation through this interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from companion.model.state import CargoState, Command, QuatWXYZ, Reference, Vec3


@runtime_checkable
class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def update(self, state: CargoState, ref: Reference) -> Command: ...


@runtime_checkable
class AcceptsForceFeedforward(Protocol):
    """A load law that adds a given force to its commanded UAV force (before attitude, thrust
    and torque): how an estimated external force on the UAV is cancelled."""

    def set_uav_force_ff(self, force_enu_n: tuple[float, float, float]) -> None: ...


# the fields of a Command in its order: (quat_wxyz, thrust_n, body_rate_ff_flu_rad_s, torque_flu_nm, debug)
CommandParts = tuple[QuatWXYZ, float, Vec3, Vec3, dict[str, float]]


@runtime_checkable
class AcceptsReferenceOffset(Protocol):
    """A law that takes offsets to add to the reference's acceleration, jerk and snap beside the
    reference and gives its command's fields: `Command(*command_parts(state, ref, a, j, s))` is
    `update(state, ref')` with ref' = ref plus those offsets. How integral action corrects a law
    (companion.control.estimation) without building ref' or a second Command per step."""

    def command_parts(self, state: CargoState, ref: Reference, acc_off: Vec3, jerk_off: Vec3,
                      snap_off: Vec3) -> CommandParts: ...


# The integral action's constants and state, as its kernels take them (layouts:
# companion.control.estimation_kernels docstring): (constants, shared state, own state), float64 arrays.
EstimateArrays = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]
# debug entries wrappers add between the law's and the estimate's (preview's "preview_on")
DebugEntries = tuple[tuple[str, float], ...]


def with_estimate(debug: dict[str, float], extra: DebugEntries, sigma: float, force_x_n: float,
                  force_y_n: float) -> dict[str, float]:
    """`debug` (a fresh dict of this step's command) extended in the order every estimated
    command has (FusesEstimate): `extra`'s entries, then est_thrust_frac, est_force_x_n,
    est_force_y_n."""
    for key, value in extra:
        debug[key] = value
    debug["est_thrust_frac"] = sigma
    debug["est_force_x_n"] = force_x_n
    debug["est_force_y_n"] = force_y_n
    return debug


@runtime_checkable
class FusesEstimate(Protocol):
    """A law that runs one step of the integral action (companion.control.estimation) and itself
    with the estimate's offsets in one compiled call, for references whose target is
    `fused_target` (None: it cannot, for this wrapped law). `update_estimated(state, ref, est,
    at_uav, flown, extra)` is what the integral wrapper over `update` gives, the same to the last
    bit: the estimate's state arrays `est` updated in place for the error to `ref`, its offsets
    added to the reference flown (`flown`, None: ref; a preview flies its smoothed one) or,
    `at_uav`, its horizontal force cancelled in the law's UAV force, the thrust scaled by (1 + σ),
    debug = the law's entries, then `extra`'s, then est_thrust_frac, est_force_x_n, est_force_y_n."""

    fused_target: str | None

    def update_estimated(self, state: CargoState, ref: Reference, est: EstimateArrays, at_uav: bool,
                         flown: Reference | None = None, extra: DebugEntries = ()) -> Command: ...


def offset_reference(ref: Reference, acc_off: Vec3, jerk_off: Vec3, snap_off: Vec3) -> Reference:
    """ref with the offsets added to its acceleration, jerk and snap: what `command_parts` means,
    for a controller that only has `update`."""
    a, j, s = ref.acc_enu_m_s2, ref.jerk_enu_m_s3, ref.snap_enu_m_s4
    return Reference(
        ref.t_s, ref.pos_enu_m, ref.vel_enu_m_s,
        (a[0] + acc_off[0], a[1] + acc_off[1], a[2] + acc_off[2]),
        (j[0] + jerk_off[0], j[1] + jerk_off[1], j[2] + jerk_off[2]),
        (s[0] + snap_off[0], s[1] + snap_off[1], s[2] + snap_off[2]),
        ref.yaw_rad, ref.yaw_rate_rad_s, ref.target,
    )


@dataclass(frozen=True, slots=True)
class ControllerSet:
    """One controller family: `pose` flies the UAV alone (slack cable: Setup, Land),
    `load` flies the load through the taut cable (Pull, Raise, Track, Hold, Lower)."""

    name: str  # "dq" or "geometric"
    pose: Controller
    load: Controller
