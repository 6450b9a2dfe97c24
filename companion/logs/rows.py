"""The rows of a run log: the standard columns (`COLUMNS`) and `make_row`, which builds one row
from a measured `CargoState`, the active `Reference`, the `Command` sent and the mode. Errors,
the cable direction and its desired value are derived here, the same way for every controller:

- position error = measured position − reference position of the reference's target
  (the load in taut phases, the UAV in slack phases);
- cable direction q_c = (UAV − load)/|UAV − load| (from the load to the UAV, up when hanging);
- desired cable direction q_c^d = (a_ref + g e3)/|a_ref + g e3| (what a load following the
  reference needs, from m_l (a + g e3) = t q_c), its rate from the reference jerk;
- swing angle = angle between q_c and the vertical e3.

The command's debug dict rides along as `debug` (written as the JSON column `debug_json`). Pure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from companion.model.state import CargoState, Command, Reference

G_M_S2 = 9.81

XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")


def _vec_cols(prefix: str, comps: Sequence[str] = XYZ) -> list[str]:
    return [f"{prefix}_{c}" for c in comps]


COLUMNS: list[str] = [
    "t_s",
    "mode",
    *_vec_cols("uav_pos_enu_m"),
    *_vec_cols("uav_vel_enu_m_s"),
    *_vec_cols("uav_quat", _WXYZ),
    *_vec_cols("uav_omega_flu_rad_s"),
    *_vec_cols("load_pos_enu_m"),
    *_vec_cols("load_vel_enu_m_s"),
    "ref_target",
    *_vec_cols("ref_pos_enu_m"),
    *_vec_cols("ref_vel_enu_m_s"),
    *_vec_cols("ref_acc_enu_m_s2"),
    "ref_yaw_rad",
    *_vec_cols("pos_err_enu_m"),
    *_vec_cols("vel_err_enu_m_s"),
    "pos_err_norm_m",
    "cable_len_m",
    *_vec_cols("cable_dir"),
    *_vec_cols("cable_dir_rate_1_s"),
    *_vec_cols("cable_dir_des"),
    *_vec_cols("cable_dir_rate_des_1_s"),
    "cable_dir_err_deg",
    "swing_angle_deg",
    *_vec_cols("cmd_quat", _WXYZ),
    "cmd_thrust_n",
    *_vec_cols("cmd_rate_ff_flu_rad_s"),
    *_vec_cols("cmd_torque_flu_nm"),
    "debug_json",
]


def _unit_and_rate(
    x0: float, x1: float, x2: float, d0: float, d1: float, d2: float
) -> tuple[float, float, float, float, float, float, float]:
    """(|x|, x/|x|, d/dt of x/|x|) for a vector x and its rate d: the rate is the part of d
    across x over |x|. A vector shorter than 1e-12 gives zeros; one up to 1e-9 a zero rate."""
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if n < 1e-12:
        u0 = u1 = u2 = 0.0
        n = 0.0
    else:
        u0, u1, u2 = x0 / n, x1 / n, x2 / n
    if n > 1e-9:
        along = u0 * d0 + u1 * d1 + u2 * d2
        return n, u0, u1, u2, (d0 - u0 * along) / n, (d1 - u1 * along) / n, (d2 - u2 * along) / n
    return n, u0, u1, u2, 0.0, 0.0, 0.0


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
    """One CSV row with the standard columns (see the module docstring for the definitions).
    Plain floats (no numpy), written out component by component into dict literals: this runs
    at the control rate."""
    up0, up1, up2 = state.uav_pos_enu_m
    uv0, uv1, uv2 = state.uav_vel_enu_m_s
    uq = state.uav_quat_wxyz
    uw = state.uav_omega_flu_rad_s
    lp0, lp1, lp2 = state.load_pos_enu_m
    lv0, lv1, lv2 = state.load_vel_enu_m_s
    rp0, rp1, rp2 = up0 - lp0, up1 - lp1, up2 - lp2
    rv0, rv1, rv2 = uv0 - lv0, uv1 - lv1, uv2 - lv2
    dist, qc0, qc1, qc2, qr0, qr1, qr2 = _unit_and_rate(rp0, rp1, rp2, rv0, rv1, rv2)
    if dist > 1e-9:
        c = qc0 * 0.0 + qc1 * 0.0 + qc2 * 1.0  # qc · (0, 0, 1), as the earlier dot product
        swing = math.degrees(math.acos(min(1.0, max(-1.0, c))))
    else:
        swing = math.nan
    row: dict[str, Any] = {
        "t_s": t_s, "mode": mode,
        "uav_pos_enu_m_x": up0, "uav_pos_enu_m_y": up1, "uav_pos_enu_m_z": up2,
        "uav_vel_enu_m_s_x": uv0, "uav_vel_enu_m_s_y": uv1, "uav_vel_enu_m_s_z": uv2,
        "uav_quat_w": uq[0], "uav_quat_x": uq[1], "uav_quat_y": uq[2], "uav_quat_z": uq[3],
        "uav_omega_flu_rad_s_x": uw[0], "uav_omega_flu_rad_s_y": uw[1], "uav_omega_flu_rad_s_z": uw[2],
        "load_pos_enu_m_x": lp0, "load_pos_enu_m_y": lp1, "load_pos_enu_m_z": lp2,
        "load_vel_enu_m_s_x": lv0, "load_vel_enu_m_s_y": lv1, "load_vel_enu_m_s_z": lv2,
        "swing_angle_deg": swing,
        "cable_len_m": dist,
        "cable_dir_x": qc0, "cable_dir_y": qc1, "cable_dir_z": qc2,
        "cable_dir_rate_1_s_x": qr0, "cable_dir_rate_1_s_y": qr1, "cable_dir_rate_1_s_z": qr2,
    }
    if ref is not None:
        rp, rv, ra, rj = ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2, ref.jerk_enu_m_s3
        if ref.target == "uav":
            e0, e1, e2 = up0 - rp[0], up1 - rp[1], up2 - rp[2]
            f0, f1, f2 = uv0 - rv[0], uv1 - rv[1], uv2 - rv[2]
        else:
            e0, e1, e2 = lp0 - rp[0], lp1 - rp[1], lp2 - rp[2]
            f0, f1, f2 = lv0 - rv[0], lv1 - rv[1], lv2 - rv[2]
        a0, a1, a2 = ra[0], ra[1], ra[2] + g_m_s2
        fn, qd0, qd1, qd2, qdr0, qdr1, qdr2 = _unit_and_rate(a0, a1, a2, rj[0], rj[1], rj[2])
        if dist > 1e-9 and fn > 1e-9:
            c = qc0 * qd0 + qc1 * qd1 + qc2 * qd2
            dir_err = math.degrees(math.acos(min(1.0, max(-1.0, c))))
        else:
            dir_err = math.nan
        row.update({
            "ref_target": ref.target,
            "ref_pos_enu_m_x": rp[0], "ref_pos_enu_m_y": rp[1], "ref_pos_enu_m_z": rp[2],
            "ref_vel_enu_m_s_x": rv[0], "ref_vel_enu_m_s_y": rv[1], "ref_vel_enu_m_s_z": rv[2],
            "ref_acc_enu_m_s2_x": ra[0], "ref_acc_enu_m_s2_y": ra[1], "ref_acc_enu_m_s2_z": ra[2],
            "ref_yaw_rad": ref.yaw_rad,
            "pos_err_enu_m_x": e0, "pos_err_enu_m_y": e1, "pos_err_enu_m_z": e2,
            "vel_err_enu_m_s_x": f0, "vel_err_enu_m_s_y": f1, "vel_err_enu_m_s_z": f2,
            "pos_err_norm_m": math.sqrt(e0 * e0 + e1 * e1 + e2 * e2),
            "cable_dir_des_x": qd0, "cable_dir_des_y": qd1, "cable_dir_des_z": qd2,
            "cable_dir_rate_des_1_s_x": qdr0, "cable_dir_rate_des_1_s_y": qdr1,
            "cable_dir_rate_des_1_s_z": qdr2,
            "cable_dir_err_deg": dir_err,
        })
    if cmd is not None:
        cq, rf, tq = cmd.quat_wxyz, cmd.body_rate_ff_flu_rad_s, cmd.torque_flu_nm
        row.update({
            "cmd_quat_w": cq[0], "cmd_quat_x": cq[1], "cmd_quat_y": cq[2], "cmd_quat_z": cq[3],
            "cmd_thrust_n": cmd.thrust_n,
            "cmd_rate_ff_flu_rad_s_x": rf[0], "cmd_rate_ff_flu_rad_s_y": rf[1],
            "cmd_rate_ff_flu_rad_s_z": rf[2],
            "cmd_torque_flu_nm_x": tq[0], "cmd_torque_flu_nm_y": tq[1], "cmd_torque_flu_nm_z": tq[2],
        })
        if cmd.debug:
            row["debug"] = cmd.debug
    if extra:
        row.update(extra)
    return row


