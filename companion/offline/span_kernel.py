"""The compiled span: many control steps of one mode of the offline closed loop in one call — a
taut mode (Raise, Track, Hold, Lower) flown by the load law, or Setup's move flown by the pose
law — composed of the product's own kernels, the same floats as the Python step
(`companion.offline.span` says when it may run and what it hands back).

Each step: the measurement (the plant's state), the divergence check, the flight envelope's
cheap tests, the mode's guards, the trajectory's sample, the law with integral action, the
slack test of a load law's command, the row, then the actuator — the torque path's wrench into the
plant's fast steps, or the MAVLink boundary (lead, thrust map, NED/FRD and back) into the
stand-in inner loop's steps. A step on which anything but "stay in the mode, nothing to report"
could happen — a guard's condition starting, a limit near, a slack command, a physics event, a
quaternion that does not normalise — is not taken: every state the step had written is put back
and the span returns, so the Python step does that step, with every rule it has. Pure: no I/O.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from companion.control.geometric_kernels import geo_load_est_k, geo_pose_est_k
from companion.control.kernels import dq_load_est_k, dq_pose_est_k
from companion.flight.trajectories.paper import _raise_derivs, _track_derivs
from companion.flight.trajectories.waypoints import _waypoints_derivs
from companion.jit import jit
from companion.link.boundary import _led_setpoint_k, _sandwich_k
from sitl_sim.plant import _kernels as K

Arr = npt.NDArray[np.float64]

# the modes a span flies (gp[G_MODE])
RAISE, TRACK, HOLD, LOWER, SETUP = 1, 2, 3, 4, 5
# the trajectories it samples (their compiled derivatives)
TRAJ_HOLD, TRAJ_RAISE, TRAJ_TRACK, TRAJ_WAYPOINTS = 0, 1, 2, 3
# the laws: the load laws (taut modes), the pose laws (Setup)
LAW_DQ, LAW_GEOMETRIC, LAW_DQ_POSE, LAW_GEOMETRIC_POSE = 0, 1, 2, 3
# the guard and envelope numbers, gp's layout
G_MODE, G_L, G_SLACK_TOL, G_TRACK_ERR, G_COS_TILT, G_SPEED2, G_FENCE = 0, 1, 2, 3, 4, 5, 6
G_COS_SWING, G_LIFTOFF_M, G_LIFTOFF_T, G_GROUND_Z, G_DIV_D, G_DIV_V = 12, 13, 14, 15, 16, 17
G_SETUP_TIMEOUT, G_DWELL, G_SNAP = 18, 19, 20  # Setup's timeout; a waypoint trajectory's dwell, min-snap
G_LEN = 21
# a row's numbers: t and the state (20), the reference's vectors and yaw (13), the command (11)
ROW_LEN = 44
DEBUG_LEN = 15  # the widest law's debug values (geometric: 12 + the estimate's 3)

_ROTORS = 19  # the plant state's rotor thrusts (sitl_sim.plant.physics: _T)


@jit
def span_steps(x: Arr, P: Arr, M: Arr, U: Arr, eta: Arr, h: float, per_step: int, t_plant: float, n_max: int,
              inner: bool, G: Arr, S: Arr, qd: Arr, sp: Arr, last: Arr, tmax: float, lead: Arr,
              wrench_s: float, wrench_c: float,
              law: int, c: Arr, ce: Arr, shared: Arr, own: Arr, at_uav: bool, flat: bool, commanded: bool,
              traj: int, tk: Arr, wk: Arr, t_enter: float, t_dur: float, yaw: float, load_max_z: float,
              gp: Arr, rows: Arr, dbg: Arr, D: Arr, use_d: bool
              ) -> tuple[int, float, float, float, int, float, float]:
    """Up to n_max control steps (see the module docstring); fewer when the next one is the
    Python step's. Returns (steps done, the plant's time, the load's highest z, the largest
    constraint drift, thrust saturations, the last step's thrust (N) and reference yaw (rad)).
    Rows i < steps done hold each step's numbers (`rows`) and debug values (`dbg`). With use_d,
    D holds the disturbance rows of the n_max control periods' physics steps (the plant's
    read-ahead), loaded step by step as the plant's own stepping loads them. The trajectory's
    numbers are `tk` (1-d: Hold, PaperRaise, PaperTrack) or `wk` (the segments' rows: Waypoints)."""
    mode = int(gp[G_MODE])
    l, slack_tol, err_max = gp[G_L], gp[G_SLACK_TOL], gp[G_TRACK_ERR]
    cos_tilt_ok, speed2_ok, cos_swing_ok = gp[G_COS_TILT], gp[G_SPEED2], gp[G_COS_SWING]
    fx0, fx1, fy0, fy1, fz0, fz1 = (gp[G_FENCE], gp[G_FENCE + 1], gp[G_FENCE + 2], gp[G_FENCE + 3],
                                    gp[G_FENCE + 4], gp[G_FENCE + 5])
    div_d, div_v = gp[G_DIV_D], gp[G_DIV_V]
    load_hangs = mode != SETUP  # the swing limit (limits.Envelope: only while the load hangs)
    pose = law in (LAW_DQ_POSE, LAW_GEOMETRIC_POSE)
    yaw_last = yaw
    xs, Ms, Us = x.copy(), M.copy(), U.copy()
    Ss, qds, lasts, leads = S.copy(), qd.copy(), last.copy(), lead.copy()
    shs, owns = shared.copy(), own.copy()
    drift_max = 0.0
    saturations = 0
    thrust = 0.0
    done_steps = 0
    while done_steps < n_max:
        t = t_plant
        up0, up1, up2, uv0, uv1, uv2 = x[0], x[1], x[2], x[3], x[4], x[5]
        q0, q1, q2, q3, w0, w1, w2 = x[6], x[7], x[8], x[9], x[10], x[11], x[12]
        lp0, lp1, lp2, lv0, lv1, lv2 = x[13], x[14], x[15], x[16], x[17], x[18]
        # measure.diverged_reason: finite, inside both boxes
        if not math.isfinite(up0 + up1 + up2 + uv0 + uv1 + uv2 + q0 + q1 + q2 + q3 + lp0 + lp1 + lp2):
            break
        if not (-div_d <= up0 <= div_d and -div_d <= up1 <= div_d and -div_d <= up2 <= div_d
                and -div_v <= uv0 <= div_v and -div_v <= uv1 <= div_v and -div_v <= uv2 <= div_v):
            break
        # the flight envelope's cheap forms (limits.Envelope.exceeded): all clearly inside
        if 1.0 - 2.0 * (q1 * q1 + q2 * q2) < cos_tilt_ok:
            break
        if uv0 * uv0 + uv1 * uv1 + uv2 * uv2 >= speed2_ok or lv0 * lv0 + lv1 * lv1 + lv2 * lv2 >= speed2_ok:
            break
        if not (fx0 <= up0 <= fx1 and fy0 <= up1 <= fy1 and fz0 <= up2 <= fz1
                and fx0 <= lp0 <= fx1 and fy0 <= lp1 <= fy1 and fz0 <= lp2 <= fz1):
            break
        dx, dy, dz = up0 - lp0, up1 - lp1, up2 - lp2
        if load_hangs:
            n = math.sqrt(dx * dx + dy * dy + dz * dz)
            if not (n > 1e-9 and dz / n >= cos_swing_ok):
                break
        # the reference at t (the mode's trajectory, sampled as its `sample` does)
        local = t - t_enter
        yaw_t = yaw
        if traj == TRAJ_RAISE:
            rp, rv, ra, rj, rs = _raise_derivs(local, tk)
        elif traj == TRAJ_TRACK:
            rp, rv, ra, rj, rs = _track_derivs(local, tk)
        elif traj == TRAJ_WAYPOINTS:
            ok, wd, yaw_t = _waypoints_derivs(local, wk, gp[G_DWELL], gp[G_SNAP] != 0.0)
            if not ok:
                break  # Waypoints.sample raises: the Python step says so
            rp, rv, ra, rj, rs = wd
        else:
            rp = (tk[0], tk[1], tk[2])
            rv = ra = rj = rs = (0.0, 0.0, 0.0)
        # the mode's guards (mode_guards), each idle: the dwell timers are not running (checked
        # before the span) and no condition that would start one holds
        past = t - t_enter - t_dur + 1e-9
        max_z = load_max_z
        if mode == SETUP and not (past < 0.0 and not past > gp[G_SETUP_TIMEOUT]):
            break  # the move has ended: Setup's guard (while it moves it only keeps its dwell idle)
        slack_applies = mode != SETUP
        if mode == RAISE:
            if lp2 > max_z:
                max_z = lp2
            lifted = max_z - gp[G_GROUND_Z]
            if lifted < gp[G_LIFTOFF_M] and (local >= gp[G_LIFTOFF_T] or past >= 0.0):
                break
            slack_applies = lifted >= gp[G_LIFTOFF_M]
        if slack_applies:
            off = abs(math.sqrt(dx * dx + dy * dy + dz * dz) - l)
            if off > slack_tol:
                break
        if mode in (TRACK, HOLD):
            ex, ey, ez = lp0 - rp[0], lp1 - rp[1], lp2 - rp[2]
            if math.sqrt(ex * ex + ey * ey + ez * ez) > err_max:
                break
        if past >= 0.0:
            break
        # the load law with integral action (its state arrays updated in place: kept to put back)
        shs[:] = shared
        owns[:] = own
        d = dbg[done_steps]
        pcx = pcy = 0.0
        pcz = 1.0
        if law == LAW_DQ_POSE:
            o = dq_pose_est_k(c, ce, shared, own, t, rp[0], rp[1], rp[2], rv[0], rv[1], rv[2], up0, up1, up2,
                              uv0, uv1, uv2, q0, q1, q2, q3, w0, w1, w2, rp[0], rp[1], rp[2], rv[0], rv[1],
                              rv[2], ra[0], ra[1], ra[2], rj[0], rj[1], rj[2], yaw_t, 0.0)
            c0, c1, c2, c3, f = o[0], o[1], o[2], o[3], o[4]
            rf0, rf1, rf2, tq0, tq1, tq2 = o[5], o[6], o[7], o[8], o[9], o[10]
            for k in range(9):
                d[k] = o[11 + k]
        elif law == LAW_GEOMETRIC_POSE:
            gq, f, gw, gm, ex_, er_, sg, sfx, sfy = geo_pose_est_k(
                c, ce, shared, own, t, rp[0], rp[1], rp[2], rv[0], rv[1], rv[2], up0, up1, up2, uv0, uv1, uv2,
                q0, q1, q2, q3, w0, w1, w2, rp[0], rp[1], rp[2], rv[0], rv[1], rv[2], ra[0], ra[1], ra[2],
                rj[0], rj[1], rj[2], yaw_t, 0.0)
            c0, c1, c2, c3 = gq[0], gq[1], gq[2], gq[3]
            rf0, rf1, rf2, tq0, tq1, tq2 = gw[0], gw[1], gw[2], gm[0], gm[1], gm[2]
            d[0], d[1], d[2], d[3], d[4] = ex_, er_, sg, sfx, sfy
        elif law == LAW_DQ:
            o = dq_load_est_k(c, ce, shared, own, at_uav, t, rp[0], rp[1], rp[2], rv[0], rv[1], rv[2],
                              up0, up1, up2, uv0, uv1, uv2, lp0, lp1, lp2, lv0, lv1, lv2, q0, q1, q2, q3,
                              w0, w1, w2, rp[0], rp[1], rp[2], rv[0], rv[1], rv[2], ra[0], ra[1], ra[2],
                              rj[0], rj[1], rj[2], rs[0], rs[1], rs[2], yaw_t, 0.0)
            c0, c1, c2, c3, f = o[0], o[1], o[2], o[3], o[4]
            rf0, rf1, rf2, tq0, tq1, tq2 = o[5], o[6], o[7], o[8], o[9], o[10]
            for k in range(13):
                d[k] = o[11 + k]
            pcx, pcy, pcz = o[15], o[16], o[17]
        else:
            g = geo_load_est_k(c, ce, shared, own, flat, commanded, at_uav, t, rp[0], rp[1], rp[2], rv[0],
                               rv[1], rv[2], up0, up1, up2, uv0, uv1, uv2, q0, q1, q2, q3, w0, w1, w2,
                               lp0, lp1, lp2, lv0, lv1, lv2, rp[0], rp[1], rp[2], rv[0], rv[1], rv[2],
                               ra[0], ra[1], ra[2], rj[0], rj[1], rj[2], rs[0], rs[1], rs[2], yaw_t, 0.0)
            gq, f, gw, gm, gp_c, gF = g[0], g[1], g[2], g[3], g[7], g[8]
            c0, c1, c2, c3 = gq[0], gq[1], gq[2], gq[3]
            rf0, rf1, rf2, tq0, tq1, tq2 = gw[0], gw[1], gw[2], gm[0], gm[1], gm[2]
            pcx, pcy, pcz = gp_c[0], gp_c[1], gp_c[2]
            d[0], d[1], d[2] = g[4], g[5], g[6]
            d[3], d[4], d[5] = pcx, pcy, pcz
            d[6], d[7], d[8] = pcx, pcy, pcz
            d[9], d[10], d[11] = gF[0], gF[1], gF[2]
            d[12], d[13], d[14] = g[9], g[10], g[11]
        # mode_handover.tension_not_positive: the slack recovery is the Python step's
        if not pose and (pcz <= 0.0 or dx * pcx + dy * pcy + dz * pcz <= 0.0):
            shared[:] = shs
            own[:] = owns
            break
        r = rows[done_steps]
        r[0] = t
        for k in range(19):
            r[1 + k] = x[k]
        r[20], r[21], r[22] = rp
        r[23], r[24], r[25] = rv
        r[26], r[27], r[28] = ra
        r[29], r[30], r[31] = rj
        r[32] = yaw_t
        r[33], r[34], r[35], r[36], r[37] = c0, c1, c2, c3, f
        r[38], r[39], r[40], r[41], r[42], r[43] = rf0, rf1, rf2, tq0, tq1, tq2
        # the actuator, then the physics of the control period
        xs[:] = x
        Ms[:] = M
        Us[:] = U
        sat = False
        done, status, drift = 0, 0, 0.0
        # this control period's disturbance rows (the plant's read-ahead; unused without use_d)
        Dk = D[done_steps * per_step:] if use_d else D
        a0 = a1 = a2 = a3 = qnorm = 0.0
        if inner:
            leads[:] = lead
            Ss[:] = S
            qds[:] = qd
            lasts[:] = last
            ok, qn, norm, _, sat = _led_setpoint_k(lead, c0, c1, c2, c3, t, f)
            if ok:
                a0, a1, a2, a3 = _sandwich_k(qn[0], qn[1], qn[2], qn[3])
                qnorm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)
                ok = qnorm > 0.0 and math.isfinite(qnorm)
            if ok:
                b0, b1, b2, b3 = a0 / qnorm, a1 / qnorm, a2 / qnorm, a3 / qnorm
                k0 = int(np.rint(t_plant / h))
                done, status, drift = K.inner_steps(x, h, P, M, U, per_step, True, b0, b1, b2, b3, qd, sp,
                                                    norm, G, S, tmax, eta, last, Dk, use_d, k0)
            if not ok or status != 0:
                lead[:] = leads
                S[:] = Ss
                qd[:] = qds
                last[:] = lasts
        else:
            x[_ROTORS], x[_ROTORS + 1], x[_ROTORS + 2], x[_ROTORS + 3] = K.split_wrench(
                wrench_s, wrench_c, f, tq0, tq1, tq2)
            U[0] = 1.0
            U[5], U[6], U[7], U[8] = f, tq0, tq1, tq2
            done, status, drift = K.fast_steps(x, h, P, M, U, per_step, Dk, use_d)
            ok = True
        if not ok or status != 0 or done != per_step:
            x[:] = xs
            M[:] = Ms
            U[:] = Us
            shared[:] = shs
            own[:] = owns
            break
        if sat:
            saturations += 1
        if drift > drift_max:
            drift_max = drift
        t_plant += per_step * h
        load_max_z = max_z
        thrust = f
        yaw_last = yaw_t
        done_steps += 1
    return done_steps, t_plant, load_max_z, drift_max, saturations, thrust, yaw_last
