"""The simulator's parameter table and the PARAM protocol's value encodings.

The table holds PX4's commander/position-controller parameters, the inner-loop gains and the
simulator's own SIM_* parameters, each with a `ParamSpec` (default, range, int, read-only).
Integer parameters travel bytewise in PARAM_VALUE/PARAM_SET's float field, as PX4 does
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)."""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl_sim.errors import SitlConfigError
from sitl_sim.px4.commander import ParamSpec

__all__ = ["ParamTable", "param_id"]

_INT_TYPES = (
    mavlink.MAV_PARAM_TYPE_INT32,
    mavlink.MAV_PARAM_TYPE_UINT32,
    mavlink.MAV_PARAM_TYPE_INT8,
    mavlink.MAV_PARAM_TYPE_INT16,
    mavlink.MAV_PARAM_TYPE_UINT8,
    mavlink.MAV_PARAM_TYPE_UINT16,
)


def param_id(m: Any) -> str:
    """The parameter name of a PARAM_* message (bytes or str, NUL-padded to 16)."""
    pid = m.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return str(pid).split("\x00", 1)[0]


class ParamTable:
    """Specs and current values; `names` is the PARAM_VALUE index order (sorted)."""

    def __init__(self, specs: dict[str, ParamSpec], overrides: Mapping[str, float]) -> None:
        self.specs = specs
        self.values: dict[str, float] = {k: float(s.default) for k, s in specs.items()}
        for k, v in overrides.items():
            if k not in specs:
                raise SitlConfigError(f"unknown parameter {k!r}", field="params")
            spec = specs[k]
            if spec.read_only or not (math.isfinite(float(v)) and spec.lo <= float(v) <= spec.hi):
                raise SitlConfigError(
                    f"{k} = {v!r} is read-only or out of range {spec.lo:g}..{spec.hi:g}", field="params"
                )
            self.values[k] = float(v)
        self.names = sorted(self.values)

    def wire(self, name: str) -> tuple[float, int]:
        """PARAM_VALUE's (param_value, param_type) for `name`."""
        v = self.values[name]
        if self.specs[name].is_int:
            return struct.unpack("<f", struct.pack("<i", int(v)))[0], mavlink.MAV_PARAM_TYPE_INT32
        return float(v), mavlink.MAV_PARAM_TYPE_REAL32

    def decode_set(self, spec: ParamSpec, param_value: float, param_type: int) -> float:
        """The value a PARAM_SET asks for (integers rounded; bytewise ints unpacked)."""
        if spec.is_int and param_type in _INT_TYPES:
            return float(struct.unpack("<i", struct.pack("<f", param_value))[0])
        value = float(param_value)
        if spec.is_int and math.isfinite(value):
            value = float(round(value))
        return value

    @staticmethod
    def refusal(spec: ParamSpec, value: float) -> str | None:
        """Why `value` cannot be set (read-only, not finite, out of range), or None."""
        if spec.read_only or not math.isfinite(value) or not spec.lo <= value <= spec.hi:
            return "read-only" if spec.read_only else f"{value:g} out of range {spec.lo:g}..{spec.hi:g}"
        return None
