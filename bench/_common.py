"""What several benchmark scripts share: the timing table, synthetic whole frames, off-tool pixels, real-frame scores."""

from __future__ import annotations

import statistics
import time

import cv2
import numpy as np

from shmp.core.labels import N_CLASSES
from shmp.evaluation import Evaluation
from shmp.synthetic.generator import render_tool_frame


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


def tile(img, text: str, size: tuple, interpolation=cv2.INTER_AREA) -> np.ndarray:
    """``img`` resized to ``size`` (width, height) with ``text`` written at its top left: one cell of a figure."""
    t = np.ascontiguousarray(cv2.resize(img, size, interpolation=interpolation))
    cv2.putText(t, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return t


def whole_frames(tools, n: int, **render):
    """``n`` synthetic 640x480 frames (seed 7: instances and scenes no shipped model trained on), cycling through
    ``tools`` and the turntable's views; ``render`` goes to :func:`shmp.synthetic.render_tool_frame`."""
    tools = list(tools)
    return [render_tool_frame(tools[(7 * i) % len(tools)], (37 * i) % 300, 300, 7, (640, 480), **render)
            for i in range(n)]


def off_tool(predicted, truth) -> np.ndarray:
    """Pixels labelled an affordance more than 4 px from every labelled pixel of the ground truth (bool HxW)."""
    near = cv2.dilate((truth > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    return (predicted > 0) & ~near


def real_scores(model, dataset, records) -> dict:
    """``{protocol: {"proba": ..., "one_hot": ...}}``: :meth:`Evaluation.to_dict` of ``model``'s probability maps
    and of the one-hot maps of its labels on the labelled frames ``records`` of ``dataset``, whole frames
    (``full``) and the authors' protocol."""
    frames = [dataset.load_labelled(r) for r in records]
    maps = [model.predict_proba(f) for f in frames]
    out = {}
    for protocol in ("full", "authors"):
        ev_p, ev_1 = Evaluation(protocol), Evaluation(protocol)
        for f, P in zip(frames, maps):
            lab = np.argmax(P, axis=2).astype(np.uint8)
            ev_p.add(lab, P, f.labels, f.ranks)
            ev_1.add(lab, np.eye(N_CLASSES, dtype=np.float32)[lab], f.labels, f.ranks)
        out[protocol] = {"proba": ev_p.to_dict(), "one_hot": ev_1.to_dict()}
    return out
