"""The timing table the inference benchmarks share: median and minimum seconds per frame, ratio to the first."""

from __future__ import annotations

import statistics
import time


def print_time_table(models: dict, frames, call: str = "predict_proba", digits: int = 2) -> dict:
    """Time ``getattr(model, call)(frame)`` over ``frames`` twice after a warm-up, per model; print a Markdown table.

    Returns ``{name: median seconds}``; the ratio column is to the first model's median.
    """
    print("| model | median s / frame | min | ratio to the first |")
    print("|---|---:|---:|---:|")
    out, base = {}, None
    for name, m in models.items():
        fn = getattr(m, call)
        fn(frames[0])
        ts = []
        for f in list(frames) * 2:
            t0 = time.perf_counter()
            fn(f)
            ts.append(time.perf_counter() - t0)
        med = out[name] = statistics.median(ts)
        base = base or med
        print(f"| {name} | {med:.3f} | {min(ts):.3f} | {med / base:.{digits}f}x |")
    return out
