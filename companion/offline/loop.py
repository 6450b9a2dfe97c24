"""The offline loop itself: measure → mission step → actuate, every control period, over small
protocols (`Stepper`, `Actuator`, a measure callable), so it can be exercised without the real
plant. `run_loop` returns a `LoopOutcome` (completed, why it ended, rows, transitions); the rows
are the standard ones, kept as columns (`companion.logs.columns.RunColumns`: the RunLog's
`table` when one is given, which writes them) unless a `row_fn` makes rows of its own. No I/O of
its own."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from companion.flight.mode_state import Transition
from companion.flight.modes import ModeStep
from companion.flight.step import StepOutput
from companion.logs.columns import AppendBlock, RunColumns
from companion.logs.runlog import RunLog
from companion.model.state import CargoState
from companion.offline.measure import diverged_reason


class Stepper(Protocol):
    """The mission step (`companion.flight.step.MissionStep`, or a stand-in in tests)."""

    def step(self, state: CargoState) -> StepOutput: ...


class Spans(Protocol):
    """Many control steps at once where that gives the same flight (companion.offline.span)."""

    last_t_s: float  # the time of the last step a span flew

    def run(self, n_max: int, append_block: AppendBlock) -> int: ...


class Actuator(Protocol):
    """Applies one step's output for one control period and advances the plant."""

    def apply(self, out: StepOutput, duration_s: float) -> None: ...


@dataclass
class LoopOutcome:
    completed: bool
    reason: str
    columns: RunColumns  # the standard rows (empty with a row_fn)
    custom_rows: list[dict[str, Any]]  # a row_fn's rows
    transitions: list[Transition]
    t_end_s: float

    @property
    def rows(self) -> list[dict[str, Any]]:
        """The rows as dicts: the standard rows as `make_row` gives them, or a row_fn's."""
        return self.custom_rows if self.custom_rows or not len(self.columns) else self.columns.as_dicts()


RowFn = Callable[[float, str, CargoState, ModeStep], dict[str, Any] | None]


def run_loop(
    stepper: Stepper,
    actuator: Actuator,
    measure: Callable[[], CargoState],
    *,
    control_dt_s: float,
    max_time_s: float,
    runlog: RunLog | None = None,
    g_m_s2: float = 9.81,
    keep_mode: str | None = None,
    stop_after_mode: str | None = None,
    stop_on_abort: bool = False,
    row_fn: RowFn | None = None,
    stop_request: Callable[[], str | None] | None = None,
    spans: Spans | None = None,
) -> LoopOutcome:
    """Measure → mission step → actuate, every `control_dt_s`, until the machine says done,
    the state diverges or `max_time_s` of simulated time pass. With `stop_after_mode`, the run
    also ends (completed unless the machine has aborted) at the first step after that mode is
    left; with `stop_on_abort`, at the first step where the machine reports an abort (not
    completed, the abort's reason). The standard rows go to `runlog` when given (its `table`)
    and are returned as columns; `keep_mode` keeps only the rows of that mode (Monte Carlo keeps
    Track; not with a runlog). `row_fn(t_s, mode, state, step)` makes rows of its own instead
    (returned as dicts and written to `runlog`; None skips a row). `stop_request()` is asked
    before every step; a reason it returns ends the run there, not completed (how the CLI turns
    Ctrl-C / SIGTERM into a clean stop at a step boundary). `spans` (not with a row_fn) flies
    the steps it can many at a time, the same flight (asked before every Python step; a stop
    request is then seen between spans, at most a block of steps apart).
    Exceptions propagate; the caller closes the log."""
    if runlog is not None and keep_mode is not None:
        raise ValueError("keep_mode is not for a run log (its CSV has every row)")
    cols = runlog.table if runlog is not None else RunColumns(g_m_s2=g_m_s2, keep_mode=keep_mode)
    append = runlog.append_step if runlog is not None else cols.append
    rows: list[dict[str, Any]] = []
    transitions: list[Transition] = []
    seen_stop_mode = False
    n_max = math.ceil(max_time_s / control_dt_s) + 1
    t_s = 0.0
    step_fn, apply, diverged = stepper.step, actuator.apply, diverged_reason  # bound once, called every step
    append_block = runlog.append_block if runlog is not None else cols.append_block
    if row_fn is not None:
        spans = None
    left = n_max
    while left > 0:
        if stop_request is not None:
            why = stop_request()
            if why:
                return LoopOutcome(False, why, cols, rows, transitions, t_s)
        if spans is not None:
            # (a span never changes mode, nor starts one: the step that entered it was Python's,
            # and set seen_stop_mode)
            flown = spans.run(left, append_block)
            if flown:
                left -= flown
                t_s = spans.last_t_s
                continue
        left -= 1
        state = measure()
        t_s = state.t_s
        div = diverged(state)
        if div is not None:
            return LoopOutcome(False, f"{div} at t={t_s:.2f} s", cols, rows, transitions, t_s)
        out = step_fn(state)
        step = out.mode_step
        if out.transitions:
            for tr in out.transitions:
                transitions.append(tr)
                if runlog is not None:
                    runlog.transition(tr)
        mode = step.mode
        if stop_on_abort and step.aborted:
            why = next((tr.reason for tr in reversed(transitions) if "abort" in tr.reason), "")
            why = why or str(step.reason)
            return LoopOutcome(False, f"aborted: {why}", cols, rows, transitions, t_s)
        if stop_after_mode is not None:
            if mode == stop_after_mode:
                seen_stop_mode = True
            elif seen_stop_mode:
                aborted = step.aborted
                reason = f"left {stop_after_mode} for {mode}" + (f" ({step.reason})" if aborted else "")
                return LoopOutcome(not aborted, reason, cols, rows, transitions, t_s)
        if row_fn is None:
            append(t_s, mode, state, step.reference, step.command)
        else:
            row = row_fn(t_s, mode, state, step)
            if row is not None:
                rows.append(row)
                if runlog is not None:
                    runlog.write_row(row)
        if step.done:
            reason = step.reason or ("aborted" if step.aborted else "completed")
            return LoopOutcome(not step.aborted, reason, cols, rows, transitions, t_s)
        apply(out, control_dt_s)
    return LoopOutcome(False, f"timeout: not done after {max_time_s:g} s", cols, rows, transitions, t_s)
