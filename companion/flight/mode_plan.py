"""The planned reference the preview sees: the previous, current and (once its start time is
fixed) next phase's trajectories as absolute-time segments. Part of
`companion.flight.modes.ModeMachine`."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from itertools import pairwise
from typing import TYPE_CHECKING

import numpy as np

from companion.control.base import ControllerSet
from companion.control.factory import set_preview_source
from companion.flight.mode_state import HOLD, LOWER, RAISE, TRACK, ModeState
from companion.flight.trajectories import Hold, Trajectory, Waypoints, blend_yaw_from, make_trajectory
from companion.flight.trajectories.base import Window
from companion.model.state import CargoParams, Reference, Vec3

if TYPE_CHECKING:
    from companion.mission.schema import Mission


class ModePlan(ModeState):
    """The planned reference for the preview (see the module docstring)."""

    def __init__(self, mission: Mission, controllers: ControllerSet, params: CargoParams) -> None:
        super().__init__(mission, controllers, params)
        # the planned reference the preview sees: (absolute start time, trajectory) segments of
        # the previous, current and (once its start is fixed) next phase, one target
        self._plan: list[tuple[float, Trajectory]] = []
        self._next: tuple[str, float, Trajectory] | None = None
        self._has_preview = set_preview_source(controllers, self.planned_reference, self.planned_window)
        self._target_memo: tuple[Trajectory | None, str] = (None, "")

    def planned_reference(self, t_abs_s: float) -> Reference:
        """The planned reference at an absolute time (the preview's source): the segment of the
        plan that covers it — the previous phase, the current one, or the next once its start
        time is fixed; beyond the plan, the last segment's end holds."""
        t0, traj = _segment_at(self._segments(), t_abs_s)
        return traj.sample(max(0.0, t_abs_s - t0), t_abs_s)

    def _segments(self) -> list[tuple[float, Trajectory]]:
        """The plan's (absolute start, trajectory) segments; the current phase alone before any."""
        return self._plan or [(self._t_enter, self._traj)]

    def planned_window(self, t_s: float, offsets_s: Window, target: str) -> Window | None:
        """The position, velocity and acceleration (rows of 9) of `planned_reference(t_s + offset)`
        for each offset, bit for bit, filled segment by segment (`Trajectory.fill_pva`) without a
        Reference per sample; None when a sample's target is not `target` (the preview then
        flies the reference unchanged)."""
        out = np.empty((offsets_s.shape[0], 9))
        for t0, traj, i, j in _runs(self._segments(), t_s, offsets_s):
            if i == j:
                continue
            if self._target_of(traj) != target:
                return None
            traj.fill_pva(t_s, offsets_s, i, j, t0, out)
        return out

    def _target_of(self, traj: Trajectory) -> str:
        memo_traj, memo_target = self._target_memo
        if traj is memo_traj:
            return memo_target
        target = traj.sample(0.0).target  # a trajectory's samples all have its one target
        self._target_memo = (traj, target)
        return target

    def _update_plan(self, prev: tuple[float, Trajectory] | None) -> None:
        """Publish the plan to the preview: the phase just left if it flew the same body, this
        one, and the next once its start time is fixed (the current reference's end, when the
        guard that ends this phase is only the reference's end)."""
        if not self._has_preview:
            return
        target = self._traj.sample(0.0).target
        keep = prev is not None and prev[1].sample(prev[1].duration_s).target == target
        self._plan = [prev] if keep and prev is not None else []
        self._plan.append((self._t_enter, self._traj))
        if self._abort_path:
            return
        nxt = self._plan_next()
        if nxt is not None:
            mode, traj = nxt
            t_next = self._t_enter + self._traj.duration_s
            self._next = (mode, t_next, traj)
            self._plan.append((t_next, traj))

    def _plan_next(self) -> tuple[str, Trajectory] | None:
        """The next phase's trajectory when it starts at the end of the current reference."""
        ph = self.mission.phases
        end = self._ref_end()
        if self._mode == RAISE and ph.raise_.settle_tol_m is None:
            tp = ph.track
            traj = make_trajectory(tp.trajectory, tp.params, end.pos_enu_m, end.yaw_rad, "load")
            return TRACK, blend_yaw_from(traj, end.yaw_rad)
        if self._mode == TRACK and ph.track.settle_tol_m is None:
            return HOLD, Hold(end.pos_enu_m, ph.hold.duration_s, end.yaw_rad, "load")
        if self._mode == HOLD and ph.delivery:
            return LOWER, self._lower_traj(end.pos_enu_m, end.yaw_rad)
        return None

    def _lower_traj(self, p: Vec3, yaw_rad: float) -> Trajectory:
        lp = self.mission.phases.lower
        assert lp is not None  # Lower is entered only on a delivery mission
        goal = (p[0], p[1], self._load_ground_z + lp.height_m)
        return Waypoints.from_speed(p, [goal], lp.speed_m_s, "min_snap", yaw_rad=yaw_rad, target="load")


def _segment_at(plan: Sequence[tuple[float, Trajectory]], t_abs_s: float) -> tuple[float, Trajectory]:
    """The segment of `plan` that covers `t_abs_s`: the last one starting at or before it, else
    the first."""
    seg = plan[0]
    for later in plan[1:]:
        if later[0] <= t_abs_s:
            seg = later
    return seg


def _runs(plan: Sequence[tuple[float, Trajectory]], t_s: float, offsets_s: Window
          ) -> Iterator[tuple[float, Trajectory, int, int]]:
    """(segment start, trajectory, i, j): samples i..j−1 of the window at t_s + offsets_s[k] (in
    increasing order) lie in that segment, chosen as `planned_reference` does — the last segment
    starting at or before the sample, else the first."""
    n = offsets_s.shape[0]
    starts = [seg[0] for seg in plan]
    if any(b < a for a, b in pairwise(starts)):
        # not in time order (never planned so): sample by sample, by planned_reference's rule
        for k in range(n):
            t0, traj = _segment_at(plan, t_s + float(offsets_s[k]))
            yield t0, traj, k, k + 1
        return
    # in time order: sample k is in segment m from the first k with start_m ≤ t_s + offsets_s[k]
    first = [0]
    k = 0
    for start in starts[1:]:
        while k < n and not start <= t_s + float(offsets_s[k]):
            k += 1
        first.append(k)
    first.append(n)
    for m, (t0, traj) in enumerate(plan):
        yield t0, traj, first[m], first[m + 1]
