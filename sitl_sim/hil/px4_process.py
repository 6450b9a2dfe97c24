"""Start and stop a PX4 SITL binary for an external simulator (what `run-px4 external` does).

A fresh working folder per start (etc/ copied, bin/ with the binary and its module links, no saved
parameters), `PX4_SIM_MODEL=none_iris`, parameters passed as `PX4_PARAM_<NAME>=value`. PX4 runs in
its own process group; `stop()` sends SIGTERM to that process, waits (bounded), then SIGKILL —
by pid only.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

__all__ = ["Px4NotFound", "Px4Process", "find_px4_dir"]


class Px4NotFound(ValueError):
    """DIR does not hold a PX4 SITL build (bin/px4, etc/, modules.txt)."""


def find_px4_dir(path: str | Path) -> Path:
    d = Path(path).expanduser().resolve()
    for need in ("bin/px4", "etc", "modules.txt"):
        if not (d / need).exists():
            raise Px4NotFound(f"{d}: not a PX4 SITL folder ({need} missing)")
    return d


def _env_value(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 2**31 else repr(float(v))


class Px4Process:
    """One PX4 instance in a fresh working folder (a temporary one unless `workdir` is given)."""

    def __init__(self, px4_dir: str | Path, instance: int, params: dict[str, float],
                 workdir: str | Path | None = None) -> None:
        self.px4_dir = find_px4_dir(px4_dir)
        self.instance = instance
        self.params = dict(params)
        self._own_tmp = workdir is None
        self.workdir = Path(workdir) if workdir is not None else Path(
            tempfile.mkdtemp(prefix=f"cargo-dq-px4-{instance}-"))
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def log_path(self) -> Path:
        return self.workdir / "px4.log"

    def start(self) -> int:
        w = self.workdir
        w.mkdir(parents=True, exist_ok=True)
        for name in ("etc", "bin", "eeprom", "dataman", "log"):
            p = w / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
        for p in w.glob("parameters*.bson"):
            p.unlink()
        shutil.copytree(self.px4_dir / "etc", w / "etc")
        (w / "bin").mkdir()
        for f in ("px4", "px4-alias.sh"):
            if (self.px4_dir / "bin" / f).exists():
                shutil.copy2(self.px4_dir / "bin" / f, w / "bin" / f)
        for sub in (w / "etc", w / "bin"):
            for root, dirs, files in os.walk(sub):
                for n in dirs + files:
                    with contextlib.suppress(OSError):
                        Path(root, n).chmod(Path(root, n).stat().st_mode | 0o200)
        for line in (self.px4_dir / "modules.txt").read_text().split():
            (w / "bin" / line).symlink_to("px4")
        env = {k: v for k, v in os.environ.items()
               if k not in ("PX4_SIMULATOR", "PX4_SIM_MODEL", "PX4_SIM_HOSTNAME", "PX4_SIM_HOST_ADDR")
               and not k.startswith("PX4_PARAM_")}
        env["PX4_SIM_MODEL"] = "none_iris"
        for name, value in self.params.items():
            env[f"PX4_PARAM_{name}"] = _env_value(value)
        log = self.log_path.open("wb")
        try:
            self.proc = subprocess.Popen(
                [str(w / "bin" / "px4"), "-d", "-i", str(self.instance), "-w", str(w), str(w / "etc")],
                cwd=w, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True)
        finally:
            log.close()
        (w / "px4.pid").write_text(f"{self.proc.pid}\n")
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after timeout_s (PX4 blocked waiting for a simulator ignores
        SIGTERM). Returns the exit code. The instance's /tmp/px4_lock-N may remain (harmless)."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + timeout_s
            while p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.kill()
                p.wait(timeout=timeout_s)
        return p.returncode

    def remove_workdir(self) -> None:
        if self._own_tmp:
            shutil.rmtree(self.workdir, ignore_errors=True)
