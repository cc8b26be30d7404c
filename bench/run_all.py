"""Run every benchmark script (``bench/bench_*.py``) in turn: ``make bench``.

Each script prints its own table with ratios against the peers it measured in
the same run. Pass names to run a subset: ``python bench/run_all.py omp slic``.
"""

from __future__ import annotations

import os
import platform
import runpy
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    scripts = sorted(HERE.glob("bench_*.py"))
    if argv:
        scripts = [s for s in scripts if any(a in s.stem for a in argv)]
    print(f"# shmp benchmarks  ({platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} logical cores, python {platform.python_version()})")
    failed = []
    for s in scripts:
        print(f"\n## {s.stem}   (python bench/{s.name})\n", flush=True)
        t0 = time.perf_counter()
        argv0 = sys.argv
        sys.argv = [str(s)]  # each script parses its own (empty) command line, not run_all's names
        try:
            runpy.run_path(str(s), run_name="__main__")
        except SystemExit as e:
            if e.code not in (0, None):
                failed.append(s.name)
        except Exception as e:  # a broken benchmark must not hide the others
            print(f"FAILED: {type(e).__name__}: {e}")
            failed.append(s.name)
        finally:
            sys.argv = argv0
        print(f"\n({s.stem}: {time.perf_counter() - t0:.1f} s)", flush=True)
    if failed:
        print("\nfailed:", ", ".join(failed))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
