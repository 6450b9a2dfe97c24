"""The rows of a run log: the standard columns (`COLUMNS`, laid out in `companion.logs.columns`)
and `make_row`, which builds one row as a dict from a measured `CargoState`, the active
`Reference`, the `Command` sent and the mode (`fly`'s log, one row at a time; the offline loop
keeps its rows as columns, `companion.logs.columns.RunColumns`). Errors, the cable direction and
its desired value are derived the same way for every controller and both (by the one compiled
`columns.derive_rows`):

- position error = measured position − reference position of the reference's target
  (the load in taut phases, the UAV in slack phases);
- cable direction q_c = (UAV − load)/|UAV − load| (from the load to the UAV, up when hanging);
- desired cable direction q_c^d = (a_ref + g e3)/|a_ref + g e3| (what a load following the
  reference needs, from m_l (a + g e3) = t q_c), its rate from the reference jerk;
- swing angle = angle between q_c and the vertical e3.

The command's debug dict rides along as `debug` (written as the JSON column `debug_json`). Pure.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from companion.logs.columns import (
    COLUMNS,
    FLOAT_COLUMNS,
    G_M_S2,
    XYZ,
    as_row_dict,
    derive_rows,
    raw_row,
)
from companion.model.state import CargoState, Command, Reference

__all__ = ["COLUMNS", "FLOAT_COLUMNS", "G_M_S2", "XYZ", "make_row"]


def make_row(
    t_s: float,
    mode: str,
    state: CargoState,
    ref: Reference | None,
    cmd: Command | None,
    *,
    g_m_s2: float = G_M_S2,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """One CSV row with the standard columns (see the module docstring for the definitions): the
    columns of a missing reference or command are left out; `extra` is merged in."""
    raw = np.array((raw_row(t_s, state, ref, cmd),))
    vals = derive_rows(raw, g_m_s2)[0].tolist()
    vals[0] = t_s  # as given (the other values are the state's, reference's and command's floats)
    row = as_row_dict(vals, mode, ref.target if ref is not None else None,
                      cmd.debug if cmd is not None else None, ref is not None, cmd is not None)
    if extra:
        row.update(extra)
    return row
