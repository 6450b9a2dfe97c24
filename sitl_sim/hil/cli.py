"""`sitl-sim --px4 [DIR]`: our physics as the simulator of a real PX4 SITL (docs/px4_sitl.md).

    sitl-sim --px4 [DIR] [--instance N] [--vehicle YAML] [--scenario YAML] [--seed N]
             [--speed X] [--gps-only] [--mocap-rate HZ] [--mocap-noise M] [--mocap-latency S]
             [--load-rate HZ] [--load-noise M] [--load-latency S] [--duration S]

With DIR, starts DIR's PX4 (fresh working folder, parameters from the vehicle file's `px4_params:`
and the estimator set-up of the chosen mode) and stops it by pid on every exit path; without DIR,
waits for a PX4 the user started. Bad input: one line on stderr, exit 2; a failed link: exit 1.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, NoReturn

from companion.commands.argtypes import non_negative_number, positive_number

if TYPE_CHECKING:
    from sitl_sim.hil.sensors import NoiseConfig
    from sitl_sim.plant.scenario import Scenario

__all__ = ["build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sitl-sim --px4", description="our plant as the physics of a real PX4 SITL")
    p.add_argument("--px4", nargs="?", const="", default="", metavar="DIR",
                   help="PX4 SITL folder to start (bin/px4, etc/); omit DIR to wait for a running PX4")
    p.add_argument("--instance", type=int, default=0, metavar="N", help="PX4 instance: ports 4560+N, 14540+N")
    p.add_argument("--vehicle", metavar="YAML",
                   help="vehicle file (default config/vehicles/paper_table1.yaml)")
    p.add_argument("--scenario", metavar="YAML", help="initial placement (default: Table I start)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="sensor noise seed (0)")
    p.add_argument("--speed", type=positive_number, default=1.0, metavar="X",
                   help="X times real time (1; docs/px4_sitl.md says which values keep PX4's timeouts right)")
    p.add_argument("--gps-only", action="store_true", help="GPS + magnetometer + baro, no motion capture")
    p.add_argument("--mocap-rate", type=positive_number, default=50.0, metavar="HZ",
                   help="UAV pose rate (50)")
    p.add_argument("--mocap-noise", type=non_negative_number, default=0.001, metavar="M",
                   help="UAV pose position noise sigma (0.001)")
    p.add_argument("--mocap-latency", type=non_negative_number, default=0.0, metavar="S",
                   help="UAV pose latency")
    p.add_argument("--load-rate", type=non_negative_number, default=50.0, metavar="HZ",
                   help="load ODOMETRY rate")
    p.add_argument("--load-noise", type=non_negative_number, default=0.0, metavar="M",
                   help="load noise sigma")
    p.add_argument("--load-latency", type=non_negative_number, default=0.0, metavar="S",
                   help="load latency")
    p.add_argument("--duration", type=positive_number, metavar="S",
                   help="stop after S seconds of sim time")
    p.add_argument("--connect-timeout", type=positive_number, default=60.0, metavar="S",
                   help="wait at most S for PX4 to connect (60)")
    p.add_argument("--keep-workdir", action="store_true", help="keep PX4's working folder after a clean stop")
    return p


def px4_start_params(vehicle_path: str | Path, mocap: bool, noise: NoiseConfig,
                     scenario: Scenario) -> dict[str, float]:
    """Parameters PX4 gets at start: the estimator mode's, then the vehicle file's (they win)."""
    from sitl_sim.hil.bridge import gps_px4_params, mocap_px4_params
    from sitl_sim.plant.params import load_px4_params

    out = (mocap_px4_params(noise) if mocap
           else gps_px4_params(noise, scenario.home_lat_deg, scenario.home_lon_deg))
    out.update(load_px4_params(vehicle_path))
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from sitl_sim.hil.bridge import HilBridge, HilConfig, HilError
    from sitl_sim.hil.px4_process import Px4Process
    from sitl_sim.hil.sensors import NoiseConfig
    from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, load_vehicle
    from sitl_sim.plant.scenario import default_scenario, load_scenario

    vehicle_path = args.vehicle or DEFAULT_VEHICLE_PATH
    try:
        vehicle = load_vehicle(vehicle_path)
        scenario = (load_scenario(args.scenario, vehicle.cable_length_m) if args.scenario
                    else default_scenario(vehicle.cable_length_m))
        noise = NoiseConfig(mocap_rate_hz=args.mocap_rate, mocap_pos_m=args.mocap_noise,
                            mocap_latency_s=args.mocap_latency)
        cfg = HilConfig(instance=args.instance, speed=args.speed, mocap=not args.gps_only, noise=noise,
                        seed=args.seed, load_rate_hz=args.load_rate, load_noise_m=args.load_noise,
                        load_latency_s=args.load_latency, connect_timeout_s=args.connect_timeout,
                        duration_s=args.duration)
        params = px4_start_params(vehicle_path, cfg.mocap, noise, scenario)
        px4 = Px4Process(args.px4, args.instance, params) if args.px4 else None
    except (ValueError, OSError) as exc:  # ParamsError, ScenarioError, Px4NotFound, config checks
        print(f"sitl-sim: {exc}", file=sys.stderr)
        return 2

    stop = {"now": False}

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop["now"] = True

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    bridge = HilBridge(cfg, vehicle, scenario, stop_requested=lambda: stop["now"])
    code = 0
    try:
        bridge.listen()
        if px4 is not None:
            pid = px4.start()
            print(f"sitl-sim: started PX4 (pid {pid}) in {px4.workdir}, log {px4.log_path}", flush=True)
        else:
            print(f"sitl-sim: waiting for PX4 instance {args.instance} on TCP 127.0.0.1:{bridge.sim_port}",
                  flush=True)
        mode = "GPS only" if args.gps_only else f"mocap {args.mocap_rate:g} Hz"
        print(f"sitl-sim: {vehicle.name} / {scenario.name}, {mode}, speed x{args.speed:g}, seed {args.seed}",
              flush=True)
        # --real-hardware: a real PX4 does not identify as sitl-sim; instance N is sysid N + 1
        target = f" --target-system {args.instance + 1}" if args.instance != 0 else ""
        print(f"sitl-sim: fly with: companion fly config/missions/paper_sim1.yaml "
              f"--connect udpin://127.0.0.1:{14540 + args.instance} --real-hardware{target}", flush=True)
        bridge.accept(alive=px4.alive if px4 is not None else lambda: True)
        bridge.run()
    except HilError as exc:
        print(f"sitl-sim: {exc}", file=sys.stderr)
        code = 1
    finally:
        bridge.close()
        if px4 is not None:
            px4.stop()
            if code == 0 and not args.keep_workdir:
                px4.remove_workdir()
            else:
                print(f"sitl-sim: PX4's log kept in {px4.log_path}", file=sys.stderr)
        for s, h in old.items():
            signal.signal(s, h)
    print(f"sitl-sim: stopped at t={bridge.state.t_s:.3f} s ({bridge.steps} steps, "
          f"{bridge.actuator_msgs} actuator messages)", flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
