"""shmp on a Dask cluster (``--scheduler``): same results as local, work on the workers, errors and lost workers.

The cluster is a ``distributed.LocalCluster`` of two worker processes with one
thread each; the tests are skipped where ``distributed`` is not installed
(``pip install 'shmp[cluster]'``), except those of the pickling of errors and
of the light import, which need no cluster.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from shmp.core.errors import ConfigError, DataError, FrameError, ModelFileError, ShmpError

pytestmark = pytest.mark.cluster

TINY_KINDS = ("gray", "depth")


# ------------------------------------------------------------------ no cluster needed
@pytest.mark.parametrize("err", [DataError("a/b.png", "cannot be read"), DataError(None, "no frames"),
                                 FrameError("x_depth.png", "all-zero depth"), ModelFileError("m.npz", "altered"),
                                 ConfigError("n_jobs must be positive"), ShmpError("plain")])
def test_errors_round_trip_through_pickle(err):
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is type(err)
    assert str(back) == str(err) and back.args == err.args
    for attr in ("path", "problem"):
        assert getattr(back, attr, None) == getattr(err, attr, None)


@pytest.mark.slow
@pytest.mark.subprocess
def test_import_shmp_does_not_import_dask():
    code = ("import sys, shmp, shmp.core.runtime, shmp.core.parallel, shmp.experiments.bank, shmp.core.options; "
            "assert not {'dask', 'distributed'} & set(sys.modules), sorted(m for m in sys.modules if 'dask' in m)")
    r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]


def test_worker_env_fills_only_missing_variables(monkeypatch):
    from shmp.core import cluster as _runtime

    monkeypatch.delenv("SHMP_TEST_UNSET", raising=False)
    monkeypatch.setenv("SHMP_TEST_SET", "mine")
    _runtime._set_worker_env({"SHMP_TEST_UNSET": "/shared/numba", "SHMP_TEST_SET": "client's"})
    assert os.environ["SHMP_TEST_UNSET"] == "/shared/numba" and os.environ["SHMP_TEST_SET"] == "mine"


def test_no_scheduler_is_no_cluster():
    from shmp.core.cluster import cluster_client, use_scheduler

    for s in (None, "", "  "):
        with use_scheduler(s) as c:
            assert c is None and cluster_client() is None


# ------------------------------------------------------------------ the cluster
try:
    import distributed
except ImportError:  # the tests below skip (the client fixture)
    distributed = None


@pytest.fixture(scope="module")
def client():
    if distributed is None:
        pytest.skip("dask.distributed is not installed (pip install 'shmp[cluster]')")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster, \
            distributed.Client(cluster, set_as_default=False) as c:  # shmp must not rely on a default client
        yield c


@pytest.fixture(scope="module")
def tiny_bank_setup(tiny_dataset, tmp_path_factory):
    """The tiny dataset, preset parameters, a few frames, their encoder and the local (reference) store."""
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.cache import ArrayStore
    from shmp.experiments.config import SIZE_PRESETS
    from shmp.io import UMDDataset

    ds = UMDDataset(tiny_dataset)
    params = SIZE_PRESETS["tiny"].model_params()
    recs = ds.records[::7][:8]
    bank = FeatureBank(ds, params, ArrayStore(tmp_path_factory.mktemp("store_local")), progress=False)
    enc, key = bank.encoder(ds.with_records(recs), TINY_KINDS, seed=0)
    ref = bank.features(recs, enc, key)
    return ds, params, recs, enc, key, ref


def _worker_pids(client) -> set:
    return set(client.run(os.getpid).values())


def _same_features(a, b) -> None:
    assert set(a) == set(b)
    for stem in a:
        fa, ra = a[stem]
        fb, rb = b[stem]
        for k, v in fa.to_arrays().items():
            np.testing.assert_array_equal(v, fb.to_arrays()[k], err_msg=f"{stem} {k}")
        assert (ra is None) == (rb is None)


@pytest.mark.slow
def test_cluster_is_used_and_scheduler_address_works(client):
    from shmp.core.cluster import cluster_client, cluster_slots, use_scheduler

    with use_scheduler(client.scheduler.address) as c:
        assert cluster_client() is c and c is not client
        assert cluster_slots() == 2
        # the client's numba cache reaches the workers (set there when a worker lacks it)
        want = os.environ.get("NUMBA_CACHE_DIR")
        assert set(c.run(os.environ.get, "NUMBA_CACHE_DIR").values()) == {want}
    assert cluster_client() is None


def test_unreachable_scheduler_is_a_config_error():
    from shmp.core.cluster import use_scheduler

    with pytest.raises(ConfigError, match="cannot reach the Dask scheduler"), use_scheduler("tcp://127.0.0.1:9", timeout=2):
        pass


@pytest.mark.slow
def test_feature_bank_on_cluster_same_as_local_written_by_workers(client, tiny_bank_setup, tmp_path):
    from shmp.core.cluster import use_scheduler
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.cache import ArrayStore

    ds, params, recs, enc, key, ref = tiny_bank_setup
    bank = FeatureBank(ds, params, ArrayStore(tmp_path / "store"), n_jobs=1, progress=False)  # --jobs 1
    with use_scheduler(client):
        got = bank.features(recs, enc, key)
    _same_features(ref, got)
    workers = _worker_pids(client)
    assert bank.worker_pids and bank.worker_pids <= workers and os.getpid() not in bank.worker_pids
    assert len(list((tmp_path / "store" / "features").rglob("*.npz"))) == len(recs)


def test_fit_on_rows_on_cluster_same_fits_ran_on_workers(client):
    from sklearn.svm import LinearSVC

    from shmp.core.cluster import use_scheduler
    from shmp.core.parallel import fit_on_rows

    rng = np.random.default_rng(0)
    X = rng.normal(size=(300, 12))
    y = (X[:, 0] + 0.5 * X[:, 1] > 0).astype(int) + (X[:, 2] > 1)
    w = rng.uniform(0.2, 1.0, size=300)
    rows = [None, np.arange(0, 200), np.arange(100, 300)]
    ests = lambda: [LinearSVC(C=0.1, random_state=3, dual=True, max_iter=2000) for _ in rows]
    local = fit_on_rows(ests(), rows, X, y, n_jobs=1, sample_weight=w)
    with distributed.get_task_stream(client) as ts, use_scheduler(client):
        remote = fit_on_rows(ests(), rows, X, y, n_jobs=1, sample_weight=w)
    for a, b in zip(local, remote):
        assert a.coef_.tobytes() == b.coef_.tobytes() and a.intercept_.tobytes() == b.intercept_.tobytes()
    ran = [t["worker"] for t in ts.data if "fit_rows_on_worker" in str(t["key"])]
    assert len(ran) == len(rows) and set(ran) <= set(client.scheduler_info()["workers"])


def test_worker_error_reaches_caller_as_named_error(client, tiny_bank_setup):
    from shmp.core.cluster import use_scheduler
    from shmp.core.parallel import WorkerPool
    from shmp.io import UMDDataset
    from shmp.model.frame_features import extract_frames

    enc = tiny_bank_setup[3]
    with use_scheduler(client):
        with pytest.raises(DataError, match="expected a shmp.io.Frame"):
            extract_frames([object(), object(), object()], enc)
        # a pool's failed task is reported with the error's message, the others run
        with WorkerPool(UMDDataset, 1) as pool:
            out = {i: (ok, v) for i, ok, v in pool.imap_unordered([("/nonexistent/umd",), (str(tiny_bank_setup[0].root),)])}
    assert out[0] == (False, "/nonexistent/umd: dataset folder not found")
    assert out[1][0] and isinstance(out[1][1], UMDDataset)


def test_killed_worker_tasks_redone_cache_intact(client, tiny_bank_setup, tmp_path):
    from shmp.core.cluster import use_scheduler
    from shmp.experiments.bank import FeatureBank
    from shmp.experiments.cache import ArrayStore

    ds, params, recs, enc, key, ref = tiny_bank_setup
    store = ArrayStore(tmp_path / "store")
    bank = FeatureBank(ds, params, store, progress=False)
    result, errors = {}, []

    def run():
        try:
            with use_scheduler(client):
                result.update(bank.features(recs, enc, key))
        except BaseException as e:  # noqa: BLE001 - reported by the test
            errors.append(e)

    th = threading.Thread(target=run)
    th.start()
    victim, deadline = None, time.monotonic() + 60
    while victim is None and time.monotonic() < deadline and th.is_alive():
        busy = [w for w, keys in client.processing().items()
                if any("extract_to_store" in str(k) for k in keys)]
        victim = busy[0] if busy else None
        time.sleep(0.02)
    assert victim is not None, "no extraction task was seen running"
    with contextlib.suppress(Exception):  # the worker may drop the connection as it dies
        client.run(os._exit, 1, workers=[victim], wait=False)
    th.join(timeout=300)
    assert not th.is_alive() and not errors, errors
    _same_features(ref, result)
    entries = list((tmp_path / "store" / "features").rglob("*"))
    files = [p for p in entries if p.is_file()]
    # complete, loadable entries; at most a temporary file of the killed write beside them, never an entry
    npz = [p for p in files if p.suffix == ".npz"]
    assert len(npz) == len(recs)
    for p in npz:
        with np.load(p, allow_pickle=False) as z:
            assert "X16" in z.files and "__meta__" in z.files  # the compact (float16) features
    assert all(p.name.startswith(".") for p in files if p.suffix != ".npz")
    client.wait_for_workers(2, timeout=120)


@pytest.mark.slow
def test_train_cli_same_model_bytes_on_cluster(client, tiny_dataset, tmp_path):
    from shmp.cli import main

    args = ["train", "--data", str(tiny_dataset), "--split", "category_split", "--preset", "tiny",
            "--n-segments", "60", "--max-frames-per-tool", "1", "--features", "gray,depth", "--quiet"]
    local, remote = tmp_path / "local.npz", tmp_path / "cluster.npz"
    assert main([*args, "--out", str(local), "--jobs", "1"]) == 0
    with distributed.get_task_stream(client) as ts:
        assert main([*args, "--out", str(remote), "--jobs", "1", "--scheduler", client.scheduler.address]) == 0
    assert local.read_bytes() == remote.read_bytes()
    names = {str(t["key"]).split("-")[0] for t in ts.data}
    assert any("extract_batch" in n for n in names) and any("fit_rows_on_worker" in n for n in names)


@pytest.mark.slow
def test_evaluate_cli_same_metrics_on_cluster(client, model_file, tiny_dataset, tmp_path):
    import json

    from shmp.cli import main

    out = {}
    for name, extra in (("local", []), ("cluster", ["--scheduler", client.scheduler.address])):
        d = tmp_path / name
        rc = main(["evaluate", "--model", str(model_file), "--data", str(tiny_dataset), "--split", "category_split",
                   "--out", str(d), "--jobs", "1", "--max-frames", "6", "--quiet", *extra])
        assert rc == 0
        m = json.loads((d / "metrics.json").read_text())
        out[name] = {k: m[k] for k in ("mean", "n_frames", "per_affordance") if k in m}
    assert out["local"] == out["cluster"] and out["local"]["n_frames"] == 6


def test_predict_cli_same_labels_on_cluster(client, model_file, tiny_dataset, tmp_path):
    from shmp.cli import main

    imgs = sorted(str(p) for p in (Path(tiny_dataset) / "tools").rglob("*_rgb.*"))[:3]
    for name, extra in (("local", []), ("cluster", ["--scheduler", client.scheduler.address])):
        assert main(["predict", "--model", str(model_file), "--input", *imgs, "--out", str(tmp_path / name),
                     "--jobs", "1", "--quiet", *extra]) == 0
    labels = sorted((tmp_path / "local").rglob("*_label.png"))
    assert len(labels) == 3
    for p in labels:
        assert p.read_bytes() == (tmp_path / "cluster" / p.relative_to(tmp_path / "local")).read_bytes()


@pytest.mark.slow
@pytest.mark.subprocess
def test_experiments_main_has_scheduler_option(monkeypatch):
    from shmp.core.cluster import SCHEDULER_ENV

    monkeypatch.setenv(SCHEDULER_ENV, "tcp://example:8786")
    r = subprocess.run([sys.executable, "-m", "shmp.experiments", "--help"], check=False, capture_output=True,
                       text=True, cwd=Path(__file__).resolve().parents[2])
    assert r.returncode == 0 and "--scheduler" in r.stdout


# ------------------------------------------------------------------ bounded memory: same results, fewer copies
def test_training_set_one_matrix_with_frame_views(tiny_bank_setup):
    from shmp.classify import segment_targets
    from shmp.model.training import training_set

    ref = tiny_bank_setup[5]
    feats = [ff for ff, _ in ref.values()]
    cols = np.array([5, 0, 3, 3, 17])
    ts = training_set(feats, cols, "pixels")
    want = np.concatenate([np.asarray(f.X)[:, cols] for f in feats])  # a plain copy of each frame's columns
    assert ts.X.dtype == np.float32 and np.array_equal(ts.X, want)
    for i, f in enumerate(feats):
        assert np.shares_memory(ts.frame_X[i], ts.X)
        np.testing.assert_array_equal(ts.frame_X[i], np.asarray(f.X)[:, cols])
        y, purity, npx = segment_targets(f.labels, f.segments, len(f.X))
        np.testing.assert_array_equal(ts.y[ts.bounds[i]:ts.bounds[i + 1]], y)
        np.testing.assert_array_equal(ts.sample_weight[ts.bounds[i]:ts.bounds[i + 1]], purity * npx)


@pytest.mark.slow
def test_classifier_fit_float32_same_as_float64_cast():
    from shmp.classify import SuperpixelClassifier

    rng = np.random.default_rng(1)
    X = rng.normal(size=(240, 9)).astype(np.float32)
    y = rng.integers(0, 4, size=240)
    X[y == 2, 0] += 2.0
    groups = np.repeat(np.arange(6), 40).astype(str)
    sw = rng.uniform(0, 1, size=240)
    sw[::5] = 0.0  # dropped rows
    X_before = X.copy()
    a = SuperpixelClassifier(random_state=0).fit(X, y, groups=groups, sample_weight=sw)
    b = SuperpixelClassifier(random_state=0).fit(X.astype(np.float64), y, groups=groups, sample_weight=sw)
    assert np.array_equal(X, X_before)  # the caller's matrix is left alone
    for attr in ("mean_", "scale_", "coef_", "intercept_"):
        assert getattr(a, attr).tobytes() == getattr(b, attr).tobytes(), attr
    assert a.temperature_ == b.temperature_
    # the reference standardisation: (X - mean) / scale over the weighted rows, in float64
    Xk = X[sw > 0].astype(np.float64)
    np.testing.assert_array_equal(a.mean_, Xk.mean(axis=0))
    with pytest.raises(ConfigError, match="NaN"):
        SuperpixelClassifier().fit(np.where(np.arange(9) == 3, np.nan, X).astype(np.float32), y)
