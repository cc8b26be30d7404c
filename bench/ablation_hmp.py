"""Accuracy of the HMP readings of the thesis: patch normalisation x feature layers.

Trains All + CRF models on the training tools of the category and novel
splits of a synthetic dataset (tiny preset by default) with
``patch_norm`` in {"channel", "bo"} (the layer-1 patch preprocessing of
the encoder, learned by :func:`shmp.model.training.fit_encoder` and given
to the model) and ``feature_layers`` in {"all", "tops"} (one encoder per
normalisation, shared by both layer choices) and prints the mean F^w, R^w, tau and class accuracy of each on the test tools
(authors' protocol).

    python bench/ablation_hmp.py [--data ROOT] [--preset tiny|demo] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".cache", "numba"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=None, help="UMD-layout dataset (default: a fresh tiny synthetic one)")
    ap.add_argument("--preset", default="tiny", choices=("tiny", "demo"))
    ap.add_argument("--out", default=None, help="where the model files go (default: a temporary folder)")
    args = ap.parse_args(argv)

    from shmp.core.features import resolve_features
    from shmp.experiments.config import get_size_preset
    from shmp.experiments.evaluate import evaluate_model
    from shmp.io import UMDDataset
    from shmp.model import SHMP
    from shmp.model.training import fit_encoder
    from shmp.synthetic import generate

    out = args.out or tempfile.mkdtemp(prefix="shmp-ablation-")
    root = args.data
    if root is None:
        root = os.path.join(out, "data")
        generate(args.preset, root, seed=0, progress=False)
    ds = UMDDataset(root, include_clutter=False)
    params = {**get_size_preset(args.preset).model_params(), "features": "all", "crf": True, "progress": False,
              "random_state": 0}
    print("| split | patch_norm | feature_layers | F^w | R^w | tau | class acc. | s |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for split in ("category_split", "novel_split"):
        train, _ = ds.split(split)
        encoders = {}
        for pn, fl in (("channel", "all"), ("bo", "all"), ("channel", "tops"), ("bo", "tops")):
            t0 = time.perf_counter()
            m = SHMP(**params, feature_layers=fl)
            if pn not in encoders:
                enc_seed, _ = m._seeds()  # the seed SHMP.fit_encoder gives its encoder
                enc = fit_encoder(train, resolve_features(m.features), preset=m.hmp_preset, n_patches=m.hmp_patches,
                                  dict_frames=m.dict_frames, seed=enc_seed, progress=m.progress, patch_norm=pn)
                encoders[pn] = (enc, m.extract_all(train, encoder=enc))
            enc, feats = encoders[pn]
            m.fit_features(feats, encoder=enc)
            path = os.path.join(out, f"{split}_{pn}_{fl}.npz")
            m.save(path)
            s = evaluate_model(path, root, split, protocol="authors", progress=False)[0].summary()
            print(f"| {split} | {pn} | {fl} | {s['fw']:.3f} | {s['rw']:.3f} | {s['tau']:.3f} | "
                  f"{100 * s['class_accuracy']:.1f} % | {time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
