"""The stand-in's parameters and the PARAM protocol (REQUEST_LIST, REQUEST_READ, SET) as PX4
answers it: every answer is a PARAM_VALUE; a refused set is warned about and answered with the
value kept. The table and its wire encodings are in `sitl_sim.wire.params`."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from sitl_sim.plant.inner_loop import InnerLoopGains
from sitl_sim.px4.commander import ParamSpec, commander_param_specs
from sitl_sim.wire.params import ParamTable, param_id


def simulator_param_specs(
    hover_thrust_norm: float, *, lockstep: bool, lockstep_rate_hz: float, load_compid: int
) -> dict[str, ParamSpec]:
    """PX4's commander/position-controller parameters, the inner-loop gains and our SIM_*."""
    specs = commander_param_specs(hover_thrust_norm)
    for k, v in InnerLoopGains().as_params().items():
        specs[k] = ParamSpec(v, 0.0, 10000.0)
    specs["SIM_LOCKSTEP"] = ParamSpec(1 if lockstep else 0, 0, 1, is_int=True, read_only=True)
    specs["SIM_LOCKSTEP_HZ"] = ParamSpec(lockstep_rate_hz if lockstep else 0.0, 0, 1e4, read_only=True)
    specs["SIM_ATT_RATE_FF"] = ParamSpec(0, 0, 1, is_int=True)
    specs["SIM_LOAD_COMPID"] = ParamSpec(load_compid, 1, 255, is_int=True, read_only=True)
    return specs


GAIN_NAMES = frozenset(InnerLoopGains().as_params())


def gains_from_params(params: Mapping[str, float]) -> InnerLoopGains:
    """The inner loop's gains as the parameters set them now."""
    return InnerLoopGains.from_params({k: v for k, v in params.items() if k in GAIN_NAMES})


class ParamProtocol:
    """PARAM_* handlers over ``table``; ``warn(key, text)`` reports a refused set and
    ``on_gains_changed()`` runs after an inner-loop gain was set."""

    def __init__(
        self,
        table: ParamTable,
        mav: Any,
        warn: Callable[[str, str], None],
        on_gains_changed: Callable[[], None],
    ) -> None:
        self.table = table
        self.mav = mav
        self.warn = warn
        self.on_gains_changed = on_gains_changed

    def send(self, index: int) -> None:
        names = self.table.names
        name = names[index]
        value, ptype = self.table.wire(name)
        self.mav.send(self.mav.param_value_encode(name.encode(), value, ptype, len(names), index))

    def on_request_list(self) -> None:
        for i in range(len(self.table.names)):
            self.send(i)

    def on_read(self, m: Any) -> None:
        names = self.table.names
        if m.param_index >= 0:
            if m.param_index < len(names):
                self.send(m.param_index)
            return
        name = param_id(m)
        if name in self.table.values:
            self.send(names.index(name))

    def on_set(self, m: Any) -> None:
        table = self.table
        name = param_id(m)
        spec = table.specs.get(name)
        if spec is None:
            self.warn(f"param:{name}", f"Parameter {name[:16]} not found")
            return
        idx = table.names.index(name)
        value = table.decode_set(spec, m.param_value, m.param_type)
        why = table.refusal(spec, value)
        if why is not None:
            self.warn(f"param:{name}", f"Parameter {name}: {why}")
            self.send(idx)
            return
        table.values[name] = value
        if name in GAIN_NAMES:
            self.on_gains_changed()
        self.send(idx)
