"""The resume store: every finished run is appended to `DIR/runs.jsonl` as one JSON line the
moment it arrives (flushed at once, so a crash or kill of the study loses nothing; fsync'ed at
most every `FSYNC_EVERY_S` and at the end, so a lost machine loses at most that much), after a
header line that fingerprints the study. A study that is interrupted, crashes or loses its
machine resumes (`resume=True`) from the runs on disk and redoes only the missing ones; a torn
last line (a crash mid-write) is dropped.

Every run goes through the same encode → decode round trip whether it came from a worker or
from the file (JSON floats round-trip exactly), so a resumed study aggregates bit for bit what a
fresh one would. A run's time series (`_series`: ~1,500 samples each, the ensemble figure's
input) are written as base64 of their little-endian float64 bytes, exact like the JSON floats
and ~18× cheaper to encode (0.33 against 6.1 ms a run of two controllers, in the study's own
process, which shares the cores with the workers); lists, as files before 18 Dec 2026 have
them, read too.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path
from typing import IO, Any

import numpy as np

from companion.errors import CargoDqError
from companion.offline.montecarlo.runner import RunSpec

RUNS_JSONL = "runs.jsonl"
_SERIES = ("err_norm", "load_speed", "ref_speed")
FSYNC_EVERY_S = 1.0


class MonteCarloError(CargoDqError):
    """A Monte Carlo study that cannot start or go on (bad scheduler, missing extra, a resume
    file from another study, a bad sweep key)."""


def fingerprint(spec: RunSpec) -> dict[str, Any]:
    """What must match for finished runs to be reused: everything but the number of runs (run i
    draws the same whatever the total, so a resumed study may ask for more)."""
    kw = {k: (v if isinstance(v, int | float | str | bool) or v is None
              else getattr(v, "__qualname__", str(v))) for k, v in sorted(spec.sim_kwargs.items())}
    return {
        "mission": getattr(spec.mission, "name", None),
        "mission_sha256": hashlib.sha256(repr(_without_source(spec.mission)).encode()).hexdigest(),
        "controllers": list(spec.controllers),
        "seed": spec.seed,
        "snr_db": spec.snr_db,
        "attitude_path": spec.attitude_path,
        "sim_kwargs": kw,
    }


def _without_source(mission: Any) -> Any:
    """The mission without the path it was read from (the same file named from another working
    directory is the same study)."""
    if dataclasses.is_dataclass(mission) and not isinstance(mission, type) and hasattr(mission, "source"):
        return dataclasses.replace(mission, source="")
    return mission


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _series_text(a: Any) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f8").tobytes()).decode("ascii")


def _series_array(v: Any) -> np.ndarray:
    if isinstance(v, str):
        return np.frombuffer(base64.b64decode(v), dtype="<f8").astype(float)
    return np.array(v, dtype=float)  # a list: a file written before the base64 series


def encode(result: dict[str, Any]) -> str:
    out = dict(result)
    for key, v in result.items():
        if isinstance(v, dict) and "_series" in v:
            series = dict(v["_series"])
            for k in _SERIES:
                series[k] = _series_text(series[k])
            out[key] = {**v, "_series": series}
    return json.dumps(out, default=_default, separators=(",", ":"))


def decode(line: str) -> dict[str, Any]:
    r: dict[str, Any] = json.loads(line)
    for v in r.values():
        if isinstance(v, dict) and "_series" in v:
            s = v["_series"]
            for k in _SERIES:
                s[k] = _series_array(s[k])
    return r


class RunStore:
    """Finished runs by index, mirrored to `DIR/runs.jsonl` when `out_dir` is given."""

    def __init__(self, out_dir: Path | None, spec: RunSpec, *, resume: bool = False) -> None:
        self.done: dict[int, dict[str, Any]] = {}
        self.restored = 0
        self._fh: IO[str] | None = None
        self._synced_at = time.monotonic()
        self.path = None if out_dir is None else Path(out_dir) / RUNS_JSONL
        if self.path is None:
            if resume:
                raise MonteCarloError("--resume needs an output directory", field="--resume")
            return
        fp = fingerprint(spec)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume and self.path.exists():
            self._restore(fp, spec.runs)
            self._fh = self.path.open("a", encoding="utf-8")
        else:
            self._fh = self.path.open("w", encoding="utf-8")
            self._write(json.dumps({"study": fp}, separators=(",", ":")))

    def _restore(self, fp: dict[str, Any], runs: int) -> None:
        assert self.path is not None
        lines = self.path.read_text(encoding="utf-8").splitlines()
        try:
            head = json.loads(lines[0])["study"] if lines else None
        except (ValueError, KeyError, TypeError):
            head = None
        if not isinstance(head, dict):
            raise MonteCarloError("not a Monte Carlo run file (no study header); remove it or drop --resume",
                                  file=str(self.path), line=1)
        for key, now in fp.items():
            if head.get(key) != now:
                was = head.get(key)
                what = "differs" if key == "mission_sha256" else f"was {was!r}, now {now!r}"
                raise MonteCarloError(f"cannot resume a different study ({what}); use another --out or "
                                      "drop --resume", file=str(self.path), line=1, field=key)
        good = 1
        for n, line in enumerate(lines[1:], start=2):
            try:
                r = decode(line)
                i = int(r["run"])
            except (ValueError, KeyError, TypeError):
                break  # a torn line from a crash mid-write: it and anything after are redone
            if 0 <= i < runs:
                self.done[i] = r
            good = n
        if good < len(lines):  # cut the torn tail so the file stays one JSON document per line
            self.path.write_text("\n".join(lines[:good]) + "\n", encoding="utf-8")
        self.restored = len(self.done)

    def _write(self, line: str) -> None:
        assert self._fh is not None
        self._fh.write(line + "\n")
        self._fh.flush()
        now = time.monotonic()
        if now - self._synced_at >= FSYNC_EVERY_S:
            os.fsync(self._fh.fileno())
            self._synced_at = now

    def todo(self, runs: int) -> list[int]:
        return [i for i in range(runs) if i not in self.done]

    def add(self, result: dict[str, Any]) -> dict[str, Any]:
        """Store a finished run; returns it as decoded from its line (what a resume would read)."""
        line = encode(result)
        if self._fh is not None:
            self._write(line)
        r = decode(line)
        self.done[int(r["run"])] = r
        return r

    def ordered(self) -> list[dict[str, Any]]:
        return [self.done[i] for i in sorted(self.done)]

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None
