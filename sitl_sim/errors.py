"""The simulator shell's errors: bad configuration (`SitlConfig`, its parameters, a flight mode
name). Plant-file errors are `sitl_sim.plant.params.ParamsError` and
`sitl_sim.plant.scenario.ScenarioError`; all derive from `companion.errors.CargoDqError` (and
`ValueError`, which callers caught before the common root existed)."""

from __future__ import annotations

from companion.errors import CargoDqError

__all__ = ["SitlConfigError"]


class SitlConfigError(CargoDqError, ValueError):
    """A bad simulator setting: `str()` is `field: what is wrong`."""
