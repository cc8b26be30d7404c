"""The files around a run, tried as a careless user, a flaky disk and a hostile file would (issue 28).

Each case asserts the exit status, that no traceback is printed, that the
message names the file or option, and that nothing outside the command's
own outputs changed. FIFOs stand in for every path that is not a regular
file (devices, sockets): the code refuses all of them by the same ``stat``.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from shmp.cli import main
from shmp.core.errors import DataError
from shmp.core.files import PART_SUFFIX, part_prefix
from shmp.synthetic.generator import check_output_folder

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
ENV.pop("SHMP_PARENT_PID", None)

posix_only = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")


def _clean(text: str) -> None:
    assert "Traceback" not in text and "Exception ignored" not in text, text[-3000:]


def _tree_digest(root: Path) -> dict:
    """Path -> (kind, sha256 or link target) of everything under ``root``."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p)] = ("link", os.readlink(p))
        elif p.is_file():
            out[str(p)] = ("file", hashlib.sha256(p.read_bytes()).hexdigest())
        else:
            out[str(p)] = ("other", p.stat().st_mode)
    return out


def _mini_dataset(tiny_dataset, dst, tools=("mug_01", "knife_02")):
    for t in tools:
        shutil.copytree(tiny_dataset / "tools" / t, dst / "tools" / t)
    for name in ("intrinsics.json", "manifest.json"):
        shutil.copy(tiny_dataset / name, dst / name)
    return dst


def _pair(tiny_dataset, i=0):
    rgb = sorted((tiny_dataset / "tools").glob("*/*_rgb.jpg"))[i]
    return rgb, rgb.with_name(rgb.name.replace("_rgb.jpg", "_depth.png"))


def _good_folder(tiny_dataset, dst, n=1):
    dst.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        for p in _pair(tiny_dataset, i):
            shutil.copy(p, dst / p.name)
    return dst


def _cli(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    _clean(cap.out + cap.err)
    return rc, cap.err


def _shmp(*args, timeout=180, env=None, redirect=""):
    """``python -m shmp ARGS`` in a shell with ``redirect`` (``>&-``); (rc, stderr, seconds)."""
    cmd = " ".join(map(_quote, [sys.executable, "-m", "shmp", *map(str, args)])) + " " + redirect
    t0 = time.monotonic()
    p = subprocess.run(["bash", "-c", cmd], capture_output=True, env=env or ENV, cwd=str(REPO), timeout=timeout)
    err = p.stderr.decode(errors="replace")
    _clean(err + p.stdout.decode(errors="replace"))
    return p.returncode, err, time.monotonic() - t0


def _quote(s: str) -> str:
    return "'" + s.replace("'", "'\\''") + "'"


# --------------------------------------------------------------- what is written
@posix_only
def test_outputs_that_are_not_regular_files_are_refused_before_work(tiny_dataset, tmp_path, capsys):
    fifo = tmp_path / "summary.json"
    os.mkfifo(fifo)
    rc, err = _cli(["inspect", str(tiny_dataset), "--json", str(fifo), "--quiet"], capsys)
    assert rc == 2 and f"{fifo}: --json: exists and is a FIFO" in err
    assert fifo.is_fifo()
    victim = tmp_path / "elsewhere.npz"
    victim.write_bytes(b"precious")
    link = tmp_path / "model.npz"
    link.symlink_to(victim)
    rc, err = _cli(["train", "--data", str(tiny_dataset), "--split", "category_split", "--out", str(link),
                    "--preset", "tiny", "--quiet"], capsys)
    assert rc == 2 and f"{link}: --out: exists and is a symbolic link" in err
    assert link.is_symlink() and victim.read_bytes() == b"precious"


def test_a_lock_file_that_is_a_symlink_empties_nothing(model_file, tiny_dataset, tmp_path, capsys):
    src = _good_folder(tiny_dataset, tmp_path / "in")
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".shmp.lock").symlink_to(victim)
    rc, err = _cli(["predict", "--model", str(model_file), "--input", str(src), "--out", str(out), "--quiet"], capsys)
    assert rc == 2 and ".shmp.lock: --out: lock file is a symbolic link" in err
    assert victim.read_text() == "precious"
    mdir = tmp_path / "models"
    mdir.mkdir()
    (mdir / ".m.npz.lock").symlink_to(victim)
    rc, err = _cli(["train", "--data", str(tiny_dataset), "--split", "category_split", "--out", str(mdir / "m.npz"),
                    "--preset", "tiny", "--quiet"], capsys)
    assert rc == 2 and ".m.npz.lock: --out: lock file is a symbolic link" in err
    assert victim.read_text() == "precious" and not (mdir / "m.npz").exists()


def test_predict_keeps_the_temporary_file_of_a_live_writer(model_file, tiny_dataset, tmp_path, capsys):
    src = _good_folder(tiny_dataset, tmp_path / "in")
    out = tmp_path / "out"
    out.mkdir()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = part_prefix("x").split(".")[-2].split("-")[0]
    training = out / f".m.npz.{host}-{live.pid}.q1w2e3{PART_SUFFIX}"  # `shmp train --out out/m.npz`, still writing
    left = out / f".x_label.png.{host}-{dead.pid}.a1b2c3{PART_SUFFIX}"  # a killed predict's
    try:
        training.write_bytes(b"the model being written")
        left.write_bytes(b"half")
        rc, err = _cli(["predict", "--model", str(model_file), "--input", str(src), "--out", str(out), "--quiet"],
                       capsys)
        assert rc == 0, err
        assert training.read_bytes() == b"the model being written"
        assert not left.exists() and "removed 1 temporary file(s)" in err
    finally:
        live.kill()
        live.wait()


# --------------------------------------------------------------- what is read
@posix_only
def test_fifos_and_devices_as_inputs_never_block(model_file, tiny_dataset, tmp_path):
    src = _good_folder(tiny_dataset, tmp_path / "in")
    rgb, depth = _pair(tiny_dataset, 1)
    os.mkfifo(src / rgb.name)  # an RGB path that is a FIFO
    shutil.copy(depth, src / depth.name)
    rgb2, depth2 = _pair(tiny_dataset, 2)
    shutil.copy(rgb2, src / rgb2.name)
    (src / depth2.name).symlink_to("/dev/zero")  # a depth path that is a symlink to a device
    out = tmp_path / "out"
    rc, err, seconds = _shmp("predict", "--model", model_file, "--input", src, "--out", out, "--jobs", "2",
                             "--quiet", timeout=240)
    assert rc == 1, err
    errors = {Path(e["input"]).name: e["error"] for e in json.loads((out / "errors.json").read_text())}
    assert "FIFO" in next(v for k, v in errors.items() if rgb.stem in k or rgb.name in v)
    assert any(depth2.name in v and "character device" in v for v in errors.values()), errors
    assert json.loads((out / "summary.json").read_text())["counts"]["labelled"] == 1
    ds = _mini_dataset(tiny_dataset, tmp_path / "ds")
    label = sorted(ds.glob("tools/*/*_label.mat"))[0]
    label.unlink()
    os.mkfifo(label)
    cell = sorted(ds.glob("tools/*/*_label.mat"))[-1]
    g = np.empty((1, 1), dtype=object)
    g[0, 0] = np.zeros((300, 300), np.uint8)  # a cell whose nested array whosmat does not show
    scipy.io.savemat(cell, {"gt_label": g})
    rc, err, _ = _shmp("inspect", ds, "--json", tmp_path / "s.json", "--quiet", timeout=120)
    assert rc == 1, err
    bad = json.dumps(json.loads((tmp_path / "s.json").read_text())["bad_frames"])
    assert label.name in bad and "FIFO" in bad and cell.name in bad and "MATLAB cell" in bad


def _zip_with(members: dict, compress=zipfile.ZIP_STORED) -> bytes:
    bio = io.BytesIO()
    with zipfile.ZipFile(bio, "w", compression=compress) as zf:
        for name, raw in members.items():
            zf.writestr(name, raw)
    return bio.getvalue()


def _npy(a) -> bytes:
    bio = io.BytesIO()
    np.save(bio, a)
    return bio.getvalue()


def test_model_files_are_bounded_before_inflating_or_parsing(tiny_dataset, tmp_path, capsys):
    src = _good_folder(tiny_dataset, tmp_path / "in")
    meta = np.frombuffer(json.dumps({"format": "shmp-model"}).encode(), np.uint8)
    deep = np.frombuffer(b'{"a":' + b"[" * 50_000 + b"]" * 50_000 + b"}", np.uint8)
    nan = np.frombuffer(b'{"format": "shmp-model", "x": NaN}', np.uint8)
    cases = {
        "deep.npz": (_zip_with({"__meta__.npy": _npy(deep)}), "nested"),
        "nan.npz": (_zip_with({"__meta__.npy": _npy(nan)}), "not a finite number"),
        "shape.npz": (_zip_with({"__meta__.npy": _npy(meta), "w.npy": _npy(np.zeros(4))[:-8]}), "declares shape"),
    }
    bio = io.BytesIO()
    with zipfile.ZipFile(bio, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("__meta__.npy", _npy(meta))
        with zf.open("w.npy", "w", force_zip64=True) as f:
            block = b"\0" * (1 << 22)
            for _ in range(64):  # 256 MiB of zeros, streamed: about 250 KB on disk
                f.write(block)
    cases["bomb.npz"] = (bio.getvalue(), "is compressed")  # refused before anything is inflated
    for name, (data, expect) in cases.items():
        m = tmp_path / name
        m.write_bytes(data)
        rc, err = _cli(["predict", "--model", str(m), "--input", str(src), "--out", str(tmp_path / "o"), "--quiet"],
                       capsys)
        assert rc == 2 and str(m) in err and expect in err, (name, err)


def test_damaged_json_around_a_dataset_is_named(tiny_dataset, tmp_path, capsys):
    cases = {
        "manifest.json": (b"[1, 2]", "manifest is not a JSON object"),
        "intrinsics.json": (b'{"fx": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
                            "not a valid intrinsics JSON with fx, fy, cx, cy: the file is nested 100001 levels deep"),
    }
    for i, (name, (data, expect)) in enumerate(cases.items()):
        ds = _mini_dataset(tiny_dataset, tmp_path / f"ds{i}")
        (ds / name).write_bytes(data)
        rc, err = _cli(["inspect", str(ds), "--quiet"], capsys)
        assert rc == 2 and f"{ds / name}: {expect}" in err, err
    ds = _mini_dataset(tiny_dataset, tmp_path / "nan")
    (ds / "intrinsics.json").write_text('{"fx": NaN, "fy": 1, "cx": 1, "cy": 1}')
    rc, err = _cli(["inspect", str(ds), "--quiet"], capsys)
    assert rc == 2 and ("intrinsics.json: not a valid intrinsics JSON with fx, fy, cx, cy: the file is not valid "
                        "JSON: NaN is not a finite number") in err
    intr = tmp_path / "k.json"
    intr.write_text('{"fx": 1e400, "fy": 100, "cx": 80, "cy": 60}')
    rc, err = _cli(["predict", "--input", str(tmp_path / "none"), "--out", str(tmp_path / "o"), "--intrinsics",
                    str(intr), "--quiet"], capsys)
    assert rc == 2 and f"{intr}: " in err and "not a finite number" in err


def test_an_incomplete_dataset_is_refused(tiny_dataset, tmp_path, capsys):
    ds = _mini_dataset(tiny_dataset, tmp_path / "ds")
    man = json.loads((ds / "manifest.json").read_text())
    assert man["status"] == "complete"
    man["status"] = "incomplete"
    (ds / "manifest.json").write_text(json.dumps(man))
    (ds / "intrinsics.json").unlink()  # as an interrupted run leaves it
    for argv in (["inspect", str(ds)], ["train", "--data", str(ds), "--split", "all", "--out",
                                        str(tmp_path / "m.npz"), "--preset", "tiny"]):
        rc, err = _cli([*argv, "--quiet"], capsys)
        assert rc == 2 and f"{ds / 'manifest.json'}: the dataset is marked incomplete" in err, err
    assert not (tmp_path / "m.npz").exists()


def test_generate_never_overwrites_another_dataset(real_sample_dir, tiny_dataset, tmp_path, capsys):
    copy = tmp_path / "real"
    for t in sorted((real_sample_dir / "tools").iterdir())[:2]:
        shutil.copytree(t, copy / "tools" / t.name)
    before = _tree_digest(copy)
    rc, err = _cli(["generate", "--preset", "tiny", "--out", str(copy), "--no-sheets", "--quiet"], capsys)
    assert rc == 2 and f"{copy}: is not a dataset written by shmp generate" in err and "--overwrite" in err
    (copy / "notes.txt").write_text("mine")
    rc, err = _cli(["generate", "--preset", "tiny", "--out", str(copy), "--no-sheets", "--quiet"], capsys)
    assert rc == 2 and "holds files that shmp generate does not write (notes.txt)" in err
    assert _tree_digest(copy) == {**before, str(copy / "notes.txt"): _tree_digest(copy)[str(copy / "notes.txt")]}
    check_output_folder(tiny_dataset)  # its own earlier output may be rewritten
    check_output_folder(copy, overwrite=True)
    with pytest.raises(DataError, match="not a folder"):
        check_output_folder(copy / "notes.txt")


def test_a_damaged_record_only_redoes_its_frame(model_file, tiny_dataset, tmp_path, capsys):
    src = _good_folder(tiny_dataset, tmp_path / "in")
    out = tmp_path / "out"
    argv = ["predict", "--model", str(model_file), "--input", str(src), "--out", str(out), "--quiet"]
    assert _cli(argv, capsys)[0] == 0
    rec = next(out.glob("*_record.json"))
    rec.write_bytes(b"[" * 100_000 + b"]" * 100_000)
    rc, err = _cli(argv, capsys)
    assert rc == 0, err
    assert json.loads((out / "summary.json").read_text())["counts"]["labelled"] == 1
    assert json.loads(rec.read_text())["format"] == "shmp-predict-record"


# --------------------------------------------------------------- options and environment
def test_options_and_environment_are_checked_once_with_their_names(tiny_dataset, tmp_path, capsys, monkeypatch):
    train = ["train", "--data", str(tiny_dataset), "--split", "all", "--out", str(tmp_path / "m.npz"), "--quiet"]
    for argv, expect in (
        ([*train, "--memory", "1e400GB"], "argument --memory: must be at most 1e18 bytes"),
        ([*train, "--seed", "99999999999999999999"], "argument --seed: must be in 0 .. 4294967295"),
        (["generate", "--out", str(tmp_path / "g"), "--seed", "99999999999999999999"], "argument --seed"),
        ([*train, "--data-weight", "1e-320"], "--data-weight must lie in 1e-06 .. 1e+06"),
    ):
        rc, err = _cli(argv, capsys)
        assert rc == 2 and expect in err, (argv, err)
    monkeypatch.setenv("SHMP_MEMORY", "1e400GB")
    rc, err = _cli(train, capsys)
    assert rc == 2 and "SHMP_MEMORY: must be at most 1e18 bytes" in err
    monkeypatch.delenv("SHMP_MEMORY")
    src = _good_folder(tiny_dataset, tmp_path / "in", n=3)
    for raw in ("1e400", "abc", "-1", "1e300"):
        monkeypatch.setenv("SHMP_MAX_PIXELS", raw)
        rc, err = _cli(["predict", "--input", str(src), "--out", str(tmp_path / f"o{raw}"), "--quiet"], capsys)
        assert rc == 2 and err.count("SHMP_MAX_PIXELS must be") == 1 and f"got '{raw}'" in err, err
        assert not (tmp_path / f"o{raw}").exists()
    monkeypatch.delenv("SHMP_MAX_PIXELS")
    pytest.importorskip("distributed")
    monkeypatch.setenv("SHMP_SCHEDULER", "garbage")
    t0 = time.monotonic()
    rc, err = _cli(["predict", "--input", str(src), "--out", str(tmp_path / "os"), "--quiet"], capsys)
    assert rc == 2 and "SHMP_SCHEDULER: 'garbage' is not a Dask scheduler address" in err
    assert time.monotonic() - t0 < 15


# --------------------------------------------------------------- streams and signals
def test_closed_stdout_and_stderr_change_nothing(model_file, tiny_dataset, tmp_path):
    src = _good_folder(tiny_dataset, tmp_path / "in", n=2)
    bad = src / "broken_00000001_rgb.jpg"
    bad.write_bytes(b"not a jpeg")
    shutil.copy(_pair(tiny_dataset, 0)[1], src / "broken_00000001_depth.png")
    for i, redirect in enumerate((">&-", "2>&-")):
        out = tmp_path / f"out{i}"
        rc, _, _ = _shmp("predict", "--model", model_file, "--input", src, "--out", out, redirect=redirect)
        assert rc == 1, redirect
        counts = json.loads((out / "summary.json").read_text())["counts"]
        assert counts["labelled"] == 2 and counts["failed"] == 1, (redirect, counts)
        assert "broken_00000001_rgb.jpg" in (out / "failures.txt").read_text()


def test_sighup_ends_a_command_as_sigterm_does(tiny_dataset, monkeypatch, capsys):
    import shmp.cli.inspect

    def hang_up(args):
        os.kill(os.getpid(), signal.SIGHUP)
        time.sleep(5)
        return 0

    monkeypatch.setattr(shmp.cli.inspect, "run", hang_up)
    before = signal.getsignal(signal.SIGHUP)
    t0 = time.monotonic()
    rc, err = _cli(["inspect", str(tiny_dataset)], capsys)
    assert rc == 129 and "shmp inspect: hung up (SIGHUP)" in err and time.monotonic() - t0 < 4
    assert signal.getsignal(signal.SIGHUP) == before


def test_a_tab_in_a_file_name_keeps_failures_txt_two_fields(model_file, tiny_dataset, tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    (src / "odd\tname_rgb.jpg").write_bytes(b"not a jpeg")
    shutil.copy(_pair(tiny_dataset, 0)[1], src / "odd\tname_depth.png")
    out = tmp_path / "out"
    rc, err = _cli(["predict", "--model", str(model_file), "--input", str(src), "--out", str(out), "--quiet"], capsys)
    assert rc == 2, err
    lines = (out / "failures.txt").read_text().splitlines()
    assert len(lines) == 1 and lines[0].count("\t") == 1 and "odd\\tname_rgb.jpg" in lines[0]
    assert json.loads((out / "errors.json").read_text())[0]["input"].endswith("odd\tname_rgb.jpg")


# --------------------------------------------------------------- what a model file holds and what it learned
def test_model_arrays_of_another_shape_or_dtype_are_refused_at_load(model_file, tiny_dataset, tmp_path, capsys,
                                                                    monkeypatch):
    import shmp.io.modelfile
    from shmp.io.modelfile import load_model, save_model

    src = _good_folder(tiny_dataset, tmp_path / "in")
    arrays, meta = load_model(model_file)
    n_features, n_classes = len(arrays["columns"]), len(arrays["svm/classes"])
    dictionary = next(k for k in sorted(arrays) if k.startswith("hmp/D/"))
    rows, cols = arrays[dictionary].shape
    cases = {
        "scale.npz": ({"svm/scale": arrays["svm/scale"][:-1]},
                      f"array svm/scale is float64 of shape ({n_features - 1},), expected floating-point of shape "
                      f"({n_features},) ({n_features} features)"),
        "coef.npz": ({"svm/coef": np.zeros((n_classes, n_features + 2))},
                     f"array svm/coef is float64 of shape ({n_classes}, {n_features + 2}), expected floating-point "
                     f"of shape ({n_classes}, {n_features})"),
        "intcoef.npz": ({"svm/coef": arrays["svm/coef"].astype(np.int64)}, "array svm/coef is int64"),
        "dictionary.npz": ({dictionary: arrays[dictionary][:-1]},
                           f"array {dictionary} has shape ({rows - 1}, {cols}), expected ({rows}, {cols})"),
        "extra.npz": ({"svm/extra": np.zeros(3)}, "arrays ['svm/extra'] are not part of an SHMP model file"),
    }
    for name, (change, expect) in cases.items():
        save_model(tmp_path / name, {**arrays, **change}, meta)
    with monkeypatch.context() as m:  # a writer that stores complex arrays, with a valid content hash
        m.setattr(shmp.io.modelfile, "_ALLOWED_KINDS", "biufc")
        save_model(tmp_path / "complex.npz", {**arrays, "svm/coef": arrays["svm/coef"] + 1j}, meta)
    cases["complex.npz"] = (None, "member 'svm/coef.npy' has dtype complex128 (complex128); shmp model files hold "
                                  "bool, integer and real floating-point arrays only")
    strings = _zip_with({"__meta__.npy": _npy(np.frombuffer(b"{}", np.uint8)), "svm/coef.npy": _npy(np.array(["a"]))})
    (tmp_path / "strings.npz").write_bytes(strings)
    cases["strings.npz"] = (None, "member 'svm/coef.npy' has dtype <U1")
    with pytest.raises(DataError, match="has dtype complex128"):
        save_model(tmp_path / "refused.npz", {"w": np.zeros(2, complex)}, {})
    for name, (_, expect) in cases.items():
        m = tmp_path / name
        rc, err = _cli(["predict", "--model", str(m), "--input", str(src), "--out", str(tmp_path / "o"), "--quiet"],
                       capsys)
        assert rc == 2 and f"{m}: " in err and expect in err, (name, err)
    assert not (tmp_path / "o").exists()


def test_an_out_that_is_an_input_folder_is_named(model_file, tiny_dataset, tmp_path, capsys):
    src = _good_folder(tiny_dataset, tmp_path / "in")
    before = _tree_digest(src)
    predict = ["predict", "--model", str(model_file), "--quiet"]
    rc, err = _cli([*predict, "--input", str(src), "--out", str(src)], capsys)
    assert rc == 2 and f"--out {src} is the --input folder {src}" in err, err
    rc, err = _cli([*predict, "--input", str(src), "--out", str(tmp_path)], capsys)
    assert rc == 2 and f"--input {src} is inside the --out folder {tmp_path}" in err, err
    assert _tree_digest(src) == before  # no lock, no report written into the inputs
    holder = tmp_path / "holder"
    inner = _good_folder(tiny_dataset, holder / "out")  # the only frames lie in --out, inside --input
    rc, err = _cli([*predict, "--input", str(holder), "--out", str(inner)], capsys)
    assert rc == 2 and f"no RGB images found in {holder} (outside the --out folder {inner}" in err, err
    rc, err = _cli([*predict, "--input", str(tmp_path), "--out", str(tmp_path / "labels")], capsys)
    assert rc == 0, err  # an --out inside the --input folder: the frames beside it are labelled


def test_inspect_of_a_dataset_without_frames_names_its_folder(tiny_dataset, tmp_path, capsys):
    empty = tmp_path / "empty"
    (empty / "tools").mkdir(parents=True)
    rc, err = _cli(["inspect", str(empty), "--quiet"], capsys)
    assert rc == 2 and f"{empty / 'tools'}: holds no frames" in err, err
    (empty / "tools" / "mug_01").mkdir()
    (empty / "clutter").mkdir()
    rc, err = _cli(["inspect", str(empty), "--quiet"], capsys)
    assert rc == 2 and f"{empty / 'tools'} and {empty / 'clutter'}: holds no frames" in err, err
    ds = _mini_dataset(tiny_dataset, tmp_path / "ds")
    for label in ds.glob("tools/*/*_label.mat"):
        label.unlink()
    rc, err = _cli(["inspect", str(ds), "--frames", "labelled", "--quiet"], capsys)
    assert rc == 2 and f"{ds / 'tools'}: no frame has reference labels" in err, err
    rc, err = _cli(["inspect", str(ds), "--quiet"], capsys)
    assert rc == 0, err


def test_output_names_never_start_with_a_dash(model_file, tiny_dataset, tmp_path, capsys):
    from shmp.io.discover import output_name

    src = tmp_path / "in"
    src.mkdir()
    rgb, depth = _pair(tiny_dataset, 0)
    shutil.copy(rgb, src / "-x_rgb.jpg")
    shutil.copy(depth, src / "-x_depth.png")
    out = tmp_path / "out"
    rc, err = _cli(["predict", "--model", str(model_file), "--input", str(src), "--out", str(out), "--quiet"], capsys)
    assert rc == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert not [n for n in names if n.startswith("-")], names
    label = next(n for n in names if n.endswith("_label.png"))
    assert label.startswith("_-x-") and label == output_name(src / "-x_rgb.jpg") + "_label.png"
    entry = json.loads((out / "summary.json").read_text())["frames"][0]
    assert entry["input"].endswith("-x_rgb.jpg") and entry["name"] == label[: -len("_label.png")]
    assert output_name(src / "--_rgb.jpg").startswith("_--") and output_name(src / "x_rgb.jpg").startswith("x-")


def test_a_model_that_labels_its_training_frames_background_is_flagged(tiny_dataset, tmp_path, capsys):
    from shmp.io.modelfile import load_model

    train = ["train", "--data", str(tiny_dataset), "--split", "category_split", "--preset", "tiny", "--n-segments",
             "60", "--segments-per-frame", "--max-frames-per-tool", "1", "--quiet"]
    smooth = tmp_path / "smooth.npz"  # a CRF so strong that every frame becomes one region: background
    rc, err = _cli([*train, "--crf-weight", "1000", "--out", str(smooth)], capsys)
    assert rc == 0 and f"warning: {smooth}: the model labels every training frame background (4 checked" in err, err
    check = load_model(smooth)[1]["data"]["training_check"]
    assert check["all_background"] and check["labels"] == [0] and check["n_frames"] == 4
    fine = tmp_path / "fine.npz"
    rc, err = _cli([*train, "--crf-weight", "0.1", "--out", str(fine)], capsys)
    assert rc == 0 and "labels every training frame background" not in err, err
    check = load_model(fine)[1]["data"]["training_check"]
    assert not check["all_background"] and len(check["labels"]) > 1 and len(check["frames"]) == 4
