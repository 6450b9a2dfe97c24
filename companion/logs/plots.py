"""PNG figures of a run (from its `run.csv`) and of a Monte Carlo study.

`plot_run(run_dir)` draws the paper's three Sim 1 figure equivalents from the run's CSV:
`drone_state.png` (UAV position, velocity, attitude, angular velocity), `load_state.png`
(load position and velocity, cable direction q_c and its rate, with the desired values) and
`errors.png` (load position and velocity errors, q_c − q_c^d and q̇_c − q̇_c^d). Vertical dashed
lines mark mode changes. `plot_montecarlo(result, out_dir)` draws the Sim 2 equivalents.

matplotlib is imported lazily (inside the functions, with the non-interactive Agg backend), so
importing this module costs nothing. No printing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from companion.errors import CargoDqError
from companion.logs.runlog import CSV_NAME, read_csv

_XYZ = ("x", "y", "z")
_COLORS = ("tab:red", "tab:green", "tab:blue", "tab:purple")


class PlotError(CargoDqError):
    """A run directory that cannot be plotted; `str()` is one line."""


def _plt() -> Any:  # matplotlib.pyplot, imported only when drawing
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _mode_changes(t: np.ndarray, modes: np.ndarray) -> list[tuple[float, str]]:
    out: list[tuple[float, str]] = []
    prev = None
    for ti, m in zip(t, modes):
        if m != prev:
            out.append((float(ti), str(m)))
            prev = m
    return out


def _mark_modes(ax: Any, changes: list[tuple[float, str]], label: bool, t: np.ndarray | None = None) -> None:
    if t is not None and len(t) > 1:
        ax.set_xlim(float(t[0]), float(t[-1]))  # the whole run, also where a panel has no data
    for i, (ti, m) in enumerate(changes):
        if i > 0:
            ax.axvline(ti, color="k", ls="--", lw=0.8)
        if label:
            # inside the axes, vertical, so close mode changes and the title stay readable
            ax.text(ti, 0.98, f" {m}", transform=ax.get_xaxis_transform(), fontsize=6.5, va="top",
                    ha="left", rotation=90, color="0.25")


def _vec(cols: Mapping[str, np.ndarray], prefix: str, comps: tuple[str, ...] = _XYZ) -> np.ndarray:
    n = len(cols["t_s"])
    return np.stack([cols.get(f"{prefix}_{c}", np.full(n, math.nan)) for c in comps], axis=1)


def _plot3(ax: Any, t: np.ndarray, y: np.ndarray, title: str, ylabel: str, ref: np.ndarray | None = None,
           comps: tuple[str, ...] = _XYZ) -> None:
    for i, c in enumerate(comps):
        ax.plot(t, y[:, i], color=_COLORS[i], lw=1.2, label=c)
        if ref is not None:
            ax.plot(t, ref[:, i], color=_COLORS[i], lw=0.9, ls=":", alpha=0.9)
    if not np.isfinite(y).any():
        ax.text(0.5, 0.5, "no data in this run", transform=ax.transAxes, ha="center", fontsize=8)
        ax.set_ylim(-1.0, 1.0)
    ax.set_title(title, fontsize=9)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def _quat_to_euler_deg(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    deg: np.ndarray = np.degrees(np.stack([roll, pitch, yaw], axis=1))
    return deg


def _finish_run_figure(plt: Any, fig: Any, axs: Any, changes: list[tuple[float, str]], t: np.ndarray,
                       title: str, path: Path) -> Path:
    """Mode marks (labelled on the top row), x labels on the bottom row, the title; save and close."""
    for ax in axs.flat:
        _mark_modes(ax, changes, ax is axs[0, 0] or ax is axs[0, 1], t)
    for ax in axs[1]:
        ax.set_xlabel("t [s]", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(run_dir: Path | str, out_dir: Path | str | None = None, title: str | None = None) -> list[Path]:
    """Draw drone_state.png, load_state.png and errors.png from `run_dir/run.csv`; returns the paths."""
    run_dir = Path(run_dir)
    csv_path = run_dir / CSV_NAME
    if not csv_path.is_file():
        raise PlotError(f"{run_dir}: no {CSV_NAME} in this directory")
    cols = read_csv(csv_path)
    if not cols or len(cols.get("t_s", ())) == 0:
        raise PlotError(f"{csv_path}: no rows to plot")
    out = Path(out_dir) if out_dir is not None else run_dir
    out.mkdir(parents=True, exist_ok=True)
    if title is None:  # name the run from its summary when there is one
        try:
            import json

            sj = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
            title = ", ".join(str(sj[k]) for k in ("mission", "controller") if sj.get(k)) or None
        except (OSError, ValueError):
            title = None
    plt = _plt()
    t = cols["t_s"]
    modes = cols.get("mode", np.array([""] * len(t), dtype=object))
    changes = _mode_changes(t, modes)
    target = cols.get("ref_target", np.array([""] * len(t), dtype=object))
    is_load = np.array([str(x) == "load" for x in target])
    is_uav = np.array([str(x) == "uav" for x in target])

    def masked(a: np.ndarray, mask: np.ndarray) -> np.ndarray:
        a = a.copy()
        a[~mask] = math.nan
        return a

    ref_p = _vec(cols, "ref_pos_enu_m")
    ref_v = _vec(cols, "ref_vel_enu_m_s")
    paths: list[Path] = []
    suffix = f" — {title}" if title else ""

    # drone state
    fig, axs = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    _plot3(axs[0, 0], t, _vec(cols, "uav_pos_enu_m"), "UAV position (dotted: reference while UAV-targeted)",
           "m", masked(ref_p, is_uav))
    _plot3(axs[0, 1], t, _vec(cols, "uav_vel_enu_m_s"), "UAV velocity", "m/s", masked(ref_v, is_uav))
    q = _vec(cols, "uav_quat", ("w", "x", "y", "z"))
    qc = _vec(cols, "cmd_quat", ("w", "x", "y", "z"))
    _plot3(axs[1, 0], t, _quat_to_euler_deg(q), "UAV attitude roll/pitch/yaw (dotted: commanded)", "deg",
           _quat_to_euler_deg(qc), comps=("roll", "pitch", "yaw"))
    _plot3(axs[1, 1], t, _vec(cols, "uav_omega_flu_rad_s"), "UAV angular velocity (FLU)", "rad/s")
    paths.append(_finish_run_figure(plt, fig, axs, changes, t, "Drone state" + suffix,
                                    out / "drone_state.png"))

    # load state
    fig, axs = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    _plot3(axs[0, 0], t, _vec(cols, "load_pos_enu_m"), "Load position (dotted: reference)", "m",
           masked(ref_p, is_load))
    _plot3(axs[0, 1], t, _vec(cols, "load_vel_enu_m_s"), "Load velocity (dotted: reference)", "m/s",
           masked(ref_v, is_load))
    _plot3(axs[1, 0], t, _vec(cols, "cable_dir"), "Cable direction q_c, load→UAV (dotted: q_c^d)", "-",
           masked(_vec(cols, "cable_dir_des"), is_load))
    _plot3(axs[1, 1], t, _vec(cols, "cable_dir_rate_1_s"), "Cable direction rate q̇_c (dotted: desired)",
           "1/s", masked(_vec(cols, "cable_dir_rate_des_1_s"), is_load))
    paths.append(_finish_run_figure(plt, fig, axs, changes, t, "Load state" + suffix, out / "load_state.png"))

    # errors (load-targeted phases only)
    fig, axs = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    _plot3(axs[0, 0], t, masked(_vec(cols, "pos_err_enu_m"), is_load), "Load position error", "m")
    _plot3(axs[0, 1], t, masked(_vec(cols, "vel_err_enu_m_s"), is_load), "Load velocity error", "m/s")
    _plot3(axs[1, 0], t, masked(_vec(cols, "cable_dir") - _vec(cols, "cable_dir_des"), is_load),
           "Cable direction error q_c − q_c^d", "-")
    rate_err = _vec(cols, "cable_dir_rate_1_s") - _vec(cols, "cable_dir_rate_des_1_s")
    _plot3(axs[1, 1], t, masked(rate_err, is_load),
           "Cable rate error q̇_c − q̇_c^d", "1/s")
    paths.append(_finish_run_figure(plt, fig, axs, changes, t, "Load errors" + suffix, out / "errors.png"))
    return paths


def plot_montecarlo(result: Mapping[str, Any], out_dir: Path | str) -> list[Path]:
    """Sim 2 figure equivalents from a Monte Carlo result (see companion.offline.montecarlo):
    `mc_comparison.png` (mean ± std of the load tracking error norm over time, and the mean load
    speed over time, per controller) and `mc_l2_norm.png` (the L2 norm of the tracking error per
    run, per controller, and the paired differences)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    ctrls = list(result["controllers"])
    series = result["series"]
    t = np.asarray(series["t_s"])
    paths: list[Path] = []

    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    for i, c in enumerate(ctrls):
        m = np.asarray(series[c]["err_norm_mean_m"])
        s = np.asarray(series[c]["err_norm_std_m"])
        if len(m) != len(t) or len(t) == 0:  # no run of this controller reached Track
            continue
        axs[0].plot(t, m, color=_COLORS[i], label=c)
        axs[0].fill_between(t, np.maximum(m - s, 0), m + s, color=_COLORS[i], alpha=0.2)
        vm = np.asarray(series[c]["load_speed_mean_m_s"])
        vs = np.asarray(series[c]["load_speed_std_m_s"])
        axs[1].plot(t, vm, color=_COLORS[i], label=c)
        axs[1].fill_between(t, vm - vs, vm + vs, color=_COLORS[i], alpha=0.2)
    if "ref_speed_m_s" in series and len(series["ref_speed_m_s"]) == len(t):
        axs[1].plot(t, np.asarray(series["ref_speed_m_s"]), "k:", lw=1, label="reference")
    axs[0].set_title("Load tracking error |e_p|, mean ± std over runs", fontsize=9)
    axs[0].set_ylabel("m", fontsize=8)
    axs[1].set_title("Load speed, mean ± std over runs", fontsize=9)
    axs[1].set_ylabel("m/s", fontsize=8)
    for ax in axs:
        ax.set_xlabel("t since start of Track [s]", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    p = out / "mc_comparison.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    runs = result["runs"]
    for i, c in enumerate(ctrls):
        l2 = np.array([r[c]["l2_err_m_s05"] if r[c]["l2_err_m_s05"] is not None else math.nan for r in runs])
        axs[0].plot(np.arange(len(l2)), l2, "o", ms=3, color=_COLORS[i], label=c)
    axs[0].set_title("L2 norm of the load tracking error per run", fontsize=9)
    axs[0].set_xlabel("run", fontsize=8)
    axs[0].set_ylabel("m·s^0.5", fontsize=8)
    if len(ctrls) >= 2:
        a, b = ctrls[0], ctrls[1]
        d = np.array([
            (r[a]["l2_err_m_s05"] - r[b]["l2_err_m_s05"])
            if r[a]["l2_err_m_s05"] is not None and r[b]["l2_err_m_s05"] is not None else math.nan
            for r in runs
        ])
        axs[1].hist(d[np.isfinite(d)], bins=20, color="tab:gray")
        axs[1].axvline(0.0, color="k", lw=0.8)
        axs[1].set_title(f"Paired difference of L2 norms ({a} − {b}); < 0: {a} better", fontsize=9)
        axs[1].set_xlabel("m·s^0.5", fontsize=8)
    for ax in axs:
        ax.grid(True, alpha=0.3)
    axs[0].legend(fontsize=8)
    fig.tight_layout()
    p = out / "mc_l2_norm.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
