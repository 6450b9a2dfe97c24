"""Run every benchmark: `python -m benchmarks` (or `python -m benchmarks dq physics`).

Each `benchmarks/bench_*.py` has a `main()` that prints its own figures, always as ratios
against a baseline measured in the same run, because these machines are shared and noisy.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    wanted = set(argv)
    failures = 0
    for path in sorted(HERE.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        if wanted and name not in wanted:
            continue
        print(f"\n=== {path.name} ===", flush=True)
        spec = importlib.util.spec_from_file_location(path.stem, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        start = time.perf_counter()
        sys.argv = [str(path)]  # each main() sees its own defaults, not our selection
        try:
            spec.loader.exec_module(module)
            module.main()
        except SystemExit as exc:
            failures += bool(exc.code)
        except Exception as exc:  # a broken benchmark must not hide the others' figures
            print(f"{path.name}: failed: {exc!r}")
            failures += 1
        print(f"({path.name}: {time.perf_counter() - start:.1f} s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
