"""A corpus of bad inputs, options, signals and concurrent runs against the command line.

Every case ends with a named error or a documented warning, never a
traceback, and loses nothing: good frames are labelled, bad ones listed in
``errors.json`` / ``failures.txt`` / ``summary.json``, reruns redo exactly the
stale frames. Runs are killed with SIGKILL and SIGTERM and rerun. Tiny frames
and the tiny preset keep it fast.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import types
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from shmp.cli import main
from shmp.core.errors import FrameError, ModelFileError
from shmp.core.files import PART_SUFFIX, part_prefix
from shmp.io.discover import discover_inputs, output_name
from shmp.outputs import OUTPUT_SUFFIXES

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
ENV.pop("SHMP_PARENT_PID", None)


def _no_traceback(text: str) -> None:
    assert "Traceback" not in text and "Exception ignored" not in text, text[-3000:]


def _frames(tiny_dataset, n):
    """The first ``n`` (rgb, depth) pairs of the tiny dataset's tools."""
    rgbs = sorted((tiny_dataset / "tools").glob("*/*_rgb.jpg"))[:n]
    return [(r, r.with_name(r.name.replace("_rgb.jpg", "_depth.png"))) for r in rgbs]


def _plain_folder(tiny_dataset, dst, n):
    """``n`` good frames as a plain folder of RGB-D pairs."""
    dst.mkdir(parents=True, exist_ok=True)
    for r, d in _frames(tiny_dataset, n):
        shutil.copy(r, dst / r.name)
        shutil.copy(d, dst / d.name)
    return dst


def _predict(model_file, inputs, out, *extra):
    return main(["predict", "--model", str(model_file), "--input", *map(str, inputs), "--out", str(out), "--quiet",
                 *extra])


def _summary(out):
    return json.loads((Path(out) / "summary.json").read_text())


# ---------------------------------------------------------------------------
# the input corpus: one batch, every bad file named, every good one labelled
# ---------------------------------------------------------------------------
def _png_header_only(w, h):
    """A PNG whose IHDR declares w x h, followed by a token IDAT (it cannot be decoded in any case)."""
    def chunk(kind, body):
        return len(body).to_bytes(4, "big") + kind + body + zlib.crc32(kind + body).to_bytes(4, "big")
    ihdr = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([16, 0, 0, 0, 0])
    body = chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 4096)) + chunk(b"IEND", b"")
    return b"\x89PNG\r\n\x1a\n" + body


def _jpeg_declaring(data: bytes, w, h) -> bytes:
    """A real JPEG with its frame header (SOF0) rewritten to declare w x h."""
    i = data.index(b"\xff\xc0")
    return data[:i + 5] + h.to_bytes(2, "big") + w.to_bytes(2, "big") + data[i + 9:]


def _build_corpus(tiny_dataset, root: Path) -> dict:
    """Bad (and tricky good) inputs under ``root``: {case: (rgb path, expected error or None = labelled)}."""
    (r0, d0), (r1, d1) = _frames(tiny_dataset, 2)
    jpg, png = r0.read_bytes(), d0.read_bytes()
    rgb = cv2.imread(str(r0))
    h, w = rgb.shape[:2]
    f = root / "files"
    f.mkdir(parents=True)
    cases = {}

    def pair(name, rgb_bytes=jpg, depth_bytes=png, ext=".jpg", expect=None, depth=True):
        p = f / f"{name}_rgb{ext}"
        p.write_bytes(rgb_bytes)
        if depth:
            (f / f"{name}_depth.png").write_bytes(depth_bytes)
        cases[name] = (p, expect)
        return p

    pair("good", expect=None)
    pair("trunc_no_eoi", jpg[: len(jpg) // 2], expect="truncated JPEG")
    pair("trunc_with_eoi", jpg[: int(len(jpg) * 0.6)] + b"\xff\xd9", expect="truncated JPEG")
    pair("garbage_jpeg", b"\xff\xd8not really a jpeg\xff\xd9", expect="corrupt")
    pair("empty_rgb", b"", expect="file is empty")
    pair("text_rgb", b"hello, not an image\n", expect="not a PNG or JPEG")
    pair("rgb_16bit", cv2.imencode(".png", np.ones((h, w, 3), np.uint16))[1].tobytes(), ext=".png",
         expect="must be 8-bit")
    pair("rgb_30000px_png", _png_header_only(30000, 30000), ext=".png", expect="megapixels")
    pair("rgb_16000px_jpeg", _jpeg_declaring(jpg, 16000, 16000), expect="megapixels")
    pair("no_depth", depth=False, expect="depth partner missing")
    pair("empty_depth", depth_bytes=b"", expect="file is empty")
    pair("trunc_depth", depth_bytes=png[:40], expect="corrupt or truncated PNG")
    pair("depth_8bit", depth_bytes=cv2.imencode(".png", np.ones((h, w), np.uint8))[1].tobytes(), expect="16-bit")
    pair("depth_3ch", depth_bytes=cv2.imencode(".png", np.ones((h, w, 3), np.uint16))[1].tobytes(),
         expect="single-channel")
    pair("depth_size", depth_bytes=cv2.imencode(".png", np.full((10, 10), 800, np.uint16))[1].tobytes(),
         expect="depth is 10x10")
    pair("depth_all_zero", depth_bytes=cv2.imencode(".png", np.zeros((h, w), np.uint16))[1].tobytes(),
         expect="no valid reading")
    pair("depth_30000px", depth_bytes=_png_header_only(30000, 30000), expect="megapixels")
    pair("depth_is_jpeg", depth_bytes=jpg, expect="not a PNG")
    pair("depth_is_folder", depth=False, expect="is a folder")
    (f / "depth_is_folder_depth.png").mkdir()
    one = np.zeros((h, w), np.uint16)
    one[h // 2, w // 2] = 700
    pair("depth_one_pixel", depth_bytes=cv2.imencode(".png", one)[1].tobytes(), expect="valid readings at 1 of")
    pair("frame_1x1", cv2.imencode(".png", rgb[:1, :1])[1].tobytes(),
         cv2.imencode(".png", np.full((1, 1), 800, np.uint16))[1].tobytes(), ext=".png", expect=None)
    link = f / "dangling_rgb.jpg"
    link.symlink_to(f / "nowhere.jpg")
    (f / "dangling_depth.png").write_bytes(png)
    cases["dangling_symlink"] = (link, "file not found")
    # names that are not UTF-8: one good, one bad
    fb = os.fsencode(f)
    for stem, body in ((b"caf\xe9", jpg), (b"bad\xff", b"junk")):
        with open(os.path.join(fb, stem + b"_rgb.jpg"), "wb") as fh:
            fh.write(body)
        with open(os.path.join(fb, stem + b"_depth.png"), "wb") as fh:
            fh.write(png)
    cases["non_utf8_name_good"] = (Path(os.fsdecode(os.path.join(fb, b"caf\xe9_rgb.jpg"))), None)
    cases["non_utf8_name_bad"] = (Path(os.fsdecode(os.path.join(fb, b"bad\xff_rgb.jpg"))), "not a PNG or JPEG")
    # intrinsics.json of a folder: implausible, broken
    for sub, text, expect in (("absurd_k", {"fx": 1e-300, "fy": 570.0, "cx": 79.5, "cy": 59.5}, "implausible"),
                              ("far_k", {"fx": 142.0, "fy": 142.0, "cx": -1e9, "cy": 59.5}, "implausible"),
                              ("broken_k", "{broken", "not a valid intrinsics JSON")):
        d = root / sub
        d.mkdir()
        shutil.copy(r0, d / r0.name)
        shutil.copy(d0, d / d0.name)
        (d / "intrinsics.json").write_text(text if isinstance(text, str) else json.dumps(text))
        cases[f"intrinsics_{sub}"] = (d / r0.name, expect)
    # one stem, two inputs: f_rgb.jpg beside f.png (one depth partner), and A/cam/f, B/cam/f
    c = root / "collide"
    c.mkdir()
    shutil.copy(r0, c / "f_rgb.jpg")
    cv2.imwrite(str(c / "f.png"), cv2.imread(str(r1)))
    shutil.copy(d0, c / "f_depth.png")
    cases["same_stem_rgb_jpg"] = (c / "f_rgb.jpg", None)
    cases["same_stem_png"] = (c / "f.png", None)
    for side, (r, d) in (("A", (r0, d0)), ("B", (r1, d1))):
        cam = root / side / "cam"
        cam.mkdir(parents=True)
        shutil.copy(r, cam / "f_rgb.jpg")
        shutil.copy(d, cam / "f_depth.png")
        cases[f"same_path_tail_{side}"] = (cam / "f_rgb.jpg", None)
    return cases


@pytest.mark.slow
def test_input_corpus_one_batch(model_file, tiny_dataset, tmp_path, capsys):
    root = tmp_path / "in"
    cases = _build_corpus(tiny_dataset, root)
    (tmp_path / "notes.txt").write_text("not an image")
    missing = tmp_path / "missing_rgb.jpg"
    out = tmp_path / "out"
    rc = _predict(model_file, [root, tmp_path / "notes.txt", missing], out)
    err = capsys.readouterr().err
    _no_traceback(err)
    assert rc == 1
    summary = _summary(out)
    frames = {f["input"]: f for f in summary["frames"]}
    errors = {e["input"]: e["error"] for e in json.loads((out / "errors.json").read_text())}
    names = set()
    for case, (rgb, expect) in cases.items():
        entry = frames[str(rgb)]
        names.add(entry["name"])
        if expect is None:
            assert entry["status"] == "labelled", (case, entry)
            for suf in list(OUTPUT_SUFFIXES.values()) + ["_record.json"]:
                assert (out / f"{entry['name']}{suf}").is_file(), (case, suf)
        else:
            assert entry["status"] == "failed", (case, entry)
            assert expect in errors[str(rgb)], (case, errors[str(rgb)])
    assert len(names) == len(cases)  # one stem, many inputs: every one has its own outputs
    assert "not an image file" in errors[str(tmp_path / "notes.txt")]
    assert "input not found" in errors[str(missing)]
    # nothing lost: every input is in the summary, every failure in errors.json and failures.txt
    assert sum(summary["counts"].values()) == len(summary["frames"]) == len(cases) + 2
    assert summary["counts"]["failed"] == len(errors) == sum(e is not None for _, e in cases.values()) + 2
    txt = (out / "failures.txt").read_bytes()
    assert txt.count(b"\n") == len(errors) and b"bad\xff_rgb.jpg" in txt  # the name's own bytes
    assert not list(out.glob(".*.part"))
    # the names do not depend on the batch: one input alone gets the same name
    alone = tmp_path / "alone"
    rgb = cases["same_path_tail_A"][0]
    assert _predict(model_file, [rgb], alone) == 0
    assert (alone / f"{frames[str(rgb)]['name']}_label.png").is_file()
    assert output_name(rgb) == frames[str(rgb)]["name"]


def test_pixel_limit_is_read_from_the_header(tmp_path, monkeypatch):
    from shmp.io import umd as io

    p = tmp_path / "big_rgb.png"
    p.write_bytes(_png_header_only(30000, 30000))
    called = []
    monkeypatch.setattr(io.cv2, "imdecode", lambda *a: called.append(1))
    with pytest.raises(FrameError, match="30000x30000.*not decoded"):
        io.read_rgb(p)
    assert not called
    # configurable: a limit below a tiny frame's size refuses it, the default accepts it
    small = tmp_path / "s_rgb.png"
    monkeypatch.undo()
    cv2.imwrite(str(small), np.zeros((12, 16, 3), np.uint8))
    assert io.read_rgb(small).shape == (12, 16, 3)
    with pytest.raises(FrameError, match="above the limit"):
        io.read_rgb(small, max_pixels=100)
    monkeypatch.setenv("SHMP_MAX_PIXELS", "100")
    with pytest.raises(FrameError, match="above the limit"):
        io.read_rgb(small)


def test_max_pixels_option(model_file, tiny_dataset, tmp_path, capsys):
    src = _plain_folder(tiny_dataset, tmp_path / "in", 1)
    assert _predict(model_file, [src], tmp_path / "out", "--max-pixels", "1000") == 2  # every frame refused
    assert "above the limit of 0.001 megapixels" in capsys.readouterr().err
    assert "SHMP_MAX_PIXELS" not in os.environ  # the option lasts one command


# ---------------------------------------------------------------------------
# options: exit status 2, a message naming the option, no traceback, no output
# ---------------------------------------------------------------------------
def _crafted_model(model_file, dst, **changes):
    from shmp.io.modelfile import load_model, save_model

    arrays, meta = load_model(model_file)
    for key, value in changes.items():
        if key in meta["params"]:
            meta["params"][key] = value
        else:
            meta[key] = value
    save_model(dst, arrays, meta)  # a valid content hash over the crafted content
    return dst


def _format_1_model(model_file, dst):
    """``model_file`` rewritten as model file format version 1 (with a valid content hash)."""
    from shmp.io.modelfile import _archive_bytes, content_hash, load_model

    arrays, meta = load_model(model_file)
    meta["format_version"] = 1
    meta["content_sha256"] = content_hash(arrays, meta)
    dst.write_bytes(_archive_bytes(arrays, meta))
    return dst


@pytest.mark.parametrize("case, extra, expect", [
    ("intrinsics_empty", ["--intrinsics", ""], "--intrinsics is empty"),
    ("intrinsics_folder", ["--intrinsics", "{tmp}"], "is a folder"),
    ("intrinsics_tiny_f", ["--intrinsics", "1e-300,570,80,60"], "implausible"),
    ("intrinsics_far_c", ["--intrinsics", "570,570,-1e9,60"], "implausible"),
    ("intrinsics_words", ["--intrinsics", "a,b,c,d"], "--intrinsics"),
    ("intrinsics_missing", ["--intrinsics", "{tmp}/nope.json"], "existing JSON file"),
    ("intrinsics_bad_json", ["--intrinsics", "{tmp}/bad.json"], "not a valid intrinsics JSON"),
    ("jobs_0", ["--jobs", "0"], "--jobs"),
    ("jobs_-2", ["--jobs", "-2"], "--jobs"),
    ("jobs_word", ["--jobs", "many"], "--jobs"),
    ("max_pixels_0", ["--max-pixels", "0"], "--max-pixels"),
    ("max_pixels_word", ["--max-pixels", "big"], "--max-pixels"),
    ("out_is_file", ["--out", "{tmp}/bad.json"], "exists and is not a folder"),
    ("out_under_file", ["--out", "{tmp}/bad.json/sub"], "cannot create the folder"),
    ("model_missing", ["--model", "{tmp}/nope.npz"], "model file not found"),
    ("model_garbage", ["--model", "{tmp}/bad.json"], "not an shmp model file"),
    ("model_folder", ["--model", "{tmp}"], "not a file"),
    ("model_n_segments_1e9", ["--model", "{tmp}/seg.npz"], "n_segments must be at most"),
    ("model_features_mismatch", ["--model", "{tmp}/feat.npz"], "invalid model"),
    ("model_crf_weight_nan", ["--model", "{tmp}/crf.npz"], "crf_weight"),
    ("model_format_1", ["--model", "{tmp}/v1.npz"], "v1.npz: model file format version 1 is not supported"),
    ("input_empty_folder", ["--input", "{tmp}/empty"], "no RGB images found"),
])
def test_predict_bad_options_exit_2(model_file, tiny_dataset, tmp_path, capsys, case, extra, expect):
    src = _plain_folder(tiny_dataset, tmp_path / "in", 1)
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "empty").mkdir()
    _crafted_model(model_file, tmp_path / "seg.npz", n_segments=10**9)
    _crafted_model(model_file, tmp_path / "feat.npz", features="appearance", kinds=["rgb", "gray"])
    _crafted_model(model_file, tmp_path / "crf.npz", crf_weight=-1.0)
    _format_1_model(model_file, tmp_path / "v1.npz")
    argv = {"--model": str(model_file), "--input": str(src), "--out": str(tmp_path / "out")}
    extra = [e.replace("{tmp}", str(tmp_path)) for e in extra]
    for k in list(argv):
        if k in extra:
            argv.pop(k)
    args = ["predict", "--quiet"] + [x for kv in argv.items() for x in kv] + extra
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert expect in err, err
    _no_traceback(err)
    assert not list((tmp_path / "out").glob("*_label.png"))  # refused before any work


def test_jobs_capped_at_the_cores(model_file, tiny_dataset, tmp_path, capsys):
    src = _plain_folder(tiny_dataset, tmp_path / "in", 1)
    rc = _predict(model_file, [src], tmp_path / "out", "--jobs", "999")
    assert rc == 0
    assert "--jobs 999: this machine has" in capsys.readouterr().err


# ---------------------------------------------------------------------------
# reruns redo exactly the stale or damaged frames
# ---------------------------------------------------------------------------
@pytest.mark.slow
def test_rerun_redoes_stale_and_damaged_frames(model_file, tiny_dataset, tmp_path, capsys):
    from shmp.io.modelfile import load_model, save_model

    src = _plain_folder(tiny_dataset, tmp_path / "in", 2)
    out = tmp_path / "out"
    (a, _), (b, _) = [(src / r.name, d) for r, d in _frames(tiny_dataset, 2)]
    na, nb = output_name(a), output_name(b)

    def counts(*extra, model=model_file):
        assert _predict(model, [src], out, *extra) == 0
        c = _summary(out)["counts"]
        return c["labelled"], c["up to date"]

    assert counts() == (2, 0)
    assert counts() == (0, 2)
    label = out / f"{na}_label.png"
    data = bytearray(label.read_bytes())
    data[-20] ^= 0xFF
    label.write_bytes(bytes(data))  # a damaged output
    assert counts() == (1, 1)
    (out / f"{nb}_overlay.png").unlink()  # a missing output
    assert counts() == (1, 1)
    (out / f"{na}_record.json").write_text("{half a rec")  # a damaged record
    assert counts() == (1, 1)
    img = cv2.imread(str(a))
    img[0, 0] = 255 - img[0, 0]
    cv2.imwrite(str(a), img)  # a changed input
    assert counts() == (1, 1)
    assert counts("--intrinsics", "140,140,79.5,59.5") == (2, 0)  # new intrinsics
    assert counts("--intrinsics", "140,140,79.5,59.5") == (0, 2)
    assert counts("--intrinsics", "140,140,79.5,59.5", "--proba-dtype", "float32") == (2, 0)
    assert counts() == (2, 0)
    arrays, meta = load_model(model_file)
    meta["data"] = {**meta["data"], "note": "retrained"}
    other = tmp_path / "other.npz"
    save_model(other, arrays, meta)  # another model (another content hash)
    assert counts(model=other) == (2, 0)
    assert counts(model=other) == (0, 2)
    rec = json.loads((out / f"{na}_record.json").read_text())
    assert rec["model"]["sha256"] == load_model(other)[1]["content_sha256"]
    assert rec["inputs"]["rgb"]["path"] == str(a.resolve()) and len(rec["inputs"]["depth"]["sha256"]) == 64
    assert set(rec["outputs"]) == {"label", "overlay", "proba", "ply", "parts"}
    _no_traceback(capsys.readouterr().err)


# ---------------------------------------------------------------------------
# the output folder: lock, stale .part files, full disk
# ---------------------------------------------------------------------------
def test_lock_refuses_or_waits(model_file, tiny_dataset, tmp_path, capsys):
    from shmp.outputs.batch import OutputLock

    src = _plain_folder(tiny_dataset, tmp_path / "in", 1)
    out = tmp_path / "out"
    out.mkdir()
    held = OutputLock(out, command="another run").acquire()
    try:
        assert _predict(model_file, [src], out) == 2
        err = capsys.readouterr().err
        assert f"pid {os.getpid()}" in err and "--wait" in err
        _no_traceback(err)
        assert not (out / "summary.json").exists()  # the holder's reports are untouched
        assert main(["evaluate", "--model", str(model_file), "--data", str(tiny_dataset), "--out", str(out),
                     "--quiet"]) == 2
        threading.Timer(0.5, held.release).start()
        t0 = time.monotonic()
        assert _predict(model_file, [src], out, "--wait") == 0
        assert time.monotonic() - t0 >= 0.4
        assert "waiting for it to end" in capsys.readouterr().err
    finally:
        held.release()


def test_stale_part_files_are_removed(model_file, tiny_dataset, tmp_path, capsys):
    src = _plain_folder(tiny_dataset, tmp_path / "in", 1)
    out = tmp_path / "out"
    out.mkdir()
    stale = [out / _dead_part("x_label.png"), out / ".summary.json.zz.part"]
    for p in stale:
        p.write_bytes(b"half")
    old = time.time() - 7200  # a temporary file that names no writer (an older shmp's) counts once an hour old
    os.utime(stale[1], (old, old))
    (out / "keep.part").write_bytes(b"not ours")  # not a temporary file of shmp
    (out / ".recent.json.zz.part").write_bytes(b"maybe someone's")  # untagged and recent: kept
    assert _predict(model_file, [src], out) == 0
    assert not any(p.exists() for p in stale) and (out / "keep.part").exists()
    assert (out / ".recent.json.zz.part").exists()
    assert "removed 2 temporary file(s)" in capsys.readouterr().err


def _dead_part(name: str) -> str:
    """The temporary file name of ``name`` that a process of this host, now gone, would have written."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = part_prefix(name).split(".")[-2].split("-")[0]
    return f".{name}.{host}-{dead.pid}.x1{PART_SUFFIX}"


def _full_disk(real_tempfile, tmp_path):
    """A stand-in for the ``tempfile`` module of :mod:`shmp.io.umd` whose files are on a full disk."""
    def mkstemp(prefix="", suffix="", dir=None):
        fd = os.open("/dev/full", os.O_WRONLY)  # every write: ENOSPC
        p = real_tempfile.mktemp(prefix="full-", suffix=suffix, dir=tmp_path)
        Path(p).write_bytes(b"")
        return fd, p
    return types.SimpleNamespace(mkstemp=mkstemp, TemporaryFile=real_tempfile.TemporaryFile)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_full_disk_keeps_the_failure_list(model_file, tiny_dataset, tmp_path, monkeypatch, capsys):
    import tempfile

    from shmp.core.errors import DataError
    from shmp.io import umd as io

    src = _plain_folder(tiny_dataset, tmp_path / "in", 2)
    out = tmp_path / "out"
    # the frames' outputs cannot be written (what atomic_write_bytes raises on ENOSPC), the reports can

    def no_space(path, data):
        raise DataError(path, "cannot write: No space left on device")

    from shmp.outputs import files, parts
    monkeypatch.setattr(files, "atomic_write_bytes", no_space)
    monkeypatch.setattr(parts, "atomic_write_bytes", no_space)
    rc = _predict(model_file, [src], out)
    err = capsys.readouterr().err
    _no_traceback(err)
    assert rc == 2  # nothing usable was written
    errors = json.loads((out / "errors.json").read_text())
    assert len(errors) == 2 and all("No space left on device" in e["error"] for e in errors)
    assert _summary(out)["counts"]["failed"] == 2
    # nothing can be written: the failure list still reaches stderr
    monkeypatch.undo()
    monkeypatch.setattr(io, "tempfile", _full_disk(tempfile, tmp_path))
    shutil.rmtree(out)
    rc = _predict(model_file, [src], out)
    err = capsys.readouterr().err
    _no_traceback(err)
    assert rc == 2
    assert "could not write the report" in err and "No space left on device" in err
    assert err.count(str(src)) >= 2  # each failed input named on stderr
    assert not list(out.glob(".*.part")) and not list(out.glob("*_label.png"))


# ---------------------------------------------------------------------------
# signals: workers end with their parent, reruns finish the job
# ---------------------------------------------------------------------------
def _children(pid) -> set:
    kids = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids |= {int(x) for x in (task / "children").read_text().split()}
        except OSError:
            pass
    return kids


def _alive(pid) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in state


def _all_gone(pids, within: float = 10.0) -> None:
    t0 = time.monotonic()
    while any(_alive(p) for p in pids) and time.monotonic() - t0 < within:
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids), [Path(f"/proc/{p}/cmdline").read_bytes()[:80] for p in pids if _alive(p)]


def _records(out) -> int:
    return len(list(Path(out).glob("*_record.json")))


def _start_predict(model_file, src, out):
    return subprocess.Popen([sys.executable, "-m", "shmp", "predict", "--model", str(model_file), "--input", str(src),
                             "--out", str(out), "--jobs", "2", "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=ENV, cwd=str(REPO))


def _kill_mid_run(proc, out, sig, total, before=0):
    """Wait until this run has done some frames, send ``sig``; the worker pids seen just before."""
    t0 = time.monotonic()
    while _records(out) <= before and time.monotonic() - t0 < 120:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    workers = _children(proc.pid)
    done = _records(out)
    proc.send_signal(sig)
    assert 1 <= done < total, "the run finished before it could be killed"
    return workers


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc")
def test_sigkill_and_sigterm_then_rerun(model_file, tiny_dataset, tmp_path):
    n = 24
    src = _plain_folder(tiny_dataset, tmp_path / "in", n)
    out = tmp_path / "out"
    # SIGKILL: nothing in the parent runs; the workers notice and end, and the caller's pipes close
    proc = _start_predict(model_file, src, out)
    workers = _kill_mid_run(proc, out, signal.SIGKILL, n)
    assert len(workers) >= 2
    _, err = proc.communicate(timeout=30)  # EOF: no orphan holds the pipes
    assert proc.returncode == -signal.SIGKILL
    _all_gone(workers)
    after_kill = _records(out)
    time.sleep(1.0)
    assert _records(out) == after_kill  # nobody writes after the kill
    # SIGTERM: the parent stops its workers, writes its reports, exits 143
    proc = _start_predict(model_file, src, out)
    workers = _kill_mid_run(proc, out, signal.SIGTERM, n, before=after_kill)
    _, err = proc.communicate(timeout=30)
    err = err.decode(errors="replace")
    assert proc.returncode == 143, err
    _no_traceback(err)
    assert "terminated (SIGTERM)" in err
    _all_gone(workers)
    s = _summary(out)
    assert s["state"] == "interrupted" and s["counts"]["up to date"] >= after_kill
    assert s["counts"]["not run"] > 0
    # the rerun finishes the job: nothing redone that was done, nothing left half-written
    (out / _dead_part("leftover_label.png")).write_bytes(b"")  # what a SIGKILL between write and rename leaves
    done = _records(out)
    assert main(["predict", "--model", str(model_file), "--input", str(src), "--out", str(out), "--quiet"]) == 0
    s = _summary(out)
    assert s["counts"] == {"labelled": n - done, "up to date": done, "failed": 0, "not run": 0}
    assert _records(out) == n and not list(out.glob(".*.part"))
    for f in s["frames"]:
        for suf in OUTPUT_SUFFIXES.values():
            assert (out / f"{f['name']}{suf}").is_file()


def _die_on_3(x):
    if x == 3:
        os.kill(os.getpid(), signal.SIGKILL)  # as the kernel does when memory runs out
    if x == 4:
        raise ValueError("four is bad")
    return x * x


@pytest.mark.slow
def test_pool_worker_death_fails_only_its_task():
    from shmp.core.parallel import WorkerPool

    with WorkerPool(_die_on_3, 2, threads=1) as pool:
        got = {i: (ok, v) for i, ok, v in pool.imap_unordered([(x,) for x in range(8)])}
    assert set(got) == set(range(8))
    assert got[3][0] is False and "killed by SIGKILL" in got[3][1]
    assert got[4] == (False, "ValueError: four is bad")
    assert all(got[i] == (True, i * i) for i in (0, 1, 2, 5, 6, 7))


@pytest.mark.subprocess
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc")
def test_loky_style_worker_ends_with_its_parent(tmp_path):
    """A process started by a ``shmp`` command that imports shmp (as every loky worker does) watches it."""
    code = ("import os, subprocess, sys, time\n"
            "os.environ['SHMP_PARENT_PID'] = str(os.getpid())\n"
            "c = subprocess.Popen([sys.executable, '-c', 'import shmp.core.lifetime, time; time.sleep(120)'])\n"
            "print(c.pid, flush=True)\n"
            "time.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=ENV, cwd=str(REPO))
    child = int(parent.stdout.readline())
    time.sleep(2.0)  # the child has imported shmp.core.lifetime and watches
    assert _alive(child)
    parent.kill()
    parent.wait()
    _all_gone([child])


@pytest.mark.subprocess
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc")
def test_guardian_kills_descendants_that_never_ran_shmp(tmp_path):
    """An idle worker (it never imported shmp, so it watches nothing) still ends with the command."""
    code = ("import os, subprocess, sys, time\n"
            "from shmp.core.lifetime import start_guardian\n"
            "os.environ['SHMP_PARENT_PID'] = str(os.getpid())\n"
            "g = start_guardian()\n"
            "c = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
            "print(c.pid, flush=True)\n"
            "time.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=ENV, cwd=str(REPO))
    child = int(parent.stdout.readline())
    assert _alive(child)
    parent.kill()
    parent.wait()
    _all_gone([child])


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc")
def test_sigkill_of_train_ends_its_loky_workers(tiny_dataset, tmp_path):
    out = tmp_path / "m.npz"
    proc = subprocess.Popen([sys.executable, "-m", "shmp", "train", "--data", str(tiny_dataset), "--split",
                             "category_split", "--out", str(out), "--preset", "tiny", "--n-segments", "60",
                             "--crf-weight", "0.1", "--jobs", "2", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, cwd=str(REPO))

    def loky_workers():
        kids = _children(proc.pid)
        return {k for k in kids if b"loky" in Path(f"/proc/{k}/cmdline").read_bytes()} if kids else set()

    t0 = time.monotonic()
    while len(loky_workers()) < 2 and time.monotonic() - t0 < 120:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    kids = _children(proc.pid)
    proc.kill()
    proc.communicate(timeout=30)  # EOF: nothing holds the caller's pipes
    _all_gone(kids)
    assert not out.exists() and not list(tmp_path.glob(".m.npz.*.part"))


# ---------------------------------------------------------------------------
# evaluate, train and inspect: the same exit statuses
# ---------------------------------------------------------------------------
def _mini_dataset(tiny_dataset, dst, tools=("mug_01", "knife_02", "hammer_01")):
    for t in tools:
        shutil.copytree(tiny_dataset / "tools" / t, dst / "tools" / t)
    for name in ("intrinsics.json", "manifest.json"):
        shutil.copy(tiny_dataset / name, dst / name)
    return dst


@pytest.mark.slow
def test_evaluate_exit_status(model_file, tiny_dataset, tmp_path, capsys):
    ds = _mini_dataset(tiny_dataset, tmp_path / "ds")
    rgbs = sorted(ds.glob("tools/*/*_rgb.jpg"))
    rgbs[0].write_bytes(rgbs[0].read_bytes()[:100])
    base = ["evaluate", "--model", str(model_file), "--data", str(ds), "--split", "all", "--quiet", "--overlays", "0"]
    assert main(base + ["--out", str(tmp_path / "some")]) == 1  # one bad frame: scored without it, listed
    out = capsys.readouterr()
    assert "5 frames scored (1 bad)" in out.out and "truncated JPEG" in out.err
    d = json.loads((tmp_path / "some" / "metrics.json").read_text())
    assert d["n_frames"] == 5 and len(d["bad_frames"]) == 1
    for r in rgbs:
        r.write_bytes(b"")
    assert main(base + ["--out", str(tmp_path / "none")]) == 2  # every frame bad: nothing usable
    out = capsys.readouterr()
    assert "no frame could be scored" in out.out and "0.0%" not in out.out
    d = json.loads((tmp_path / "none" / "metrics.json").read_text())
    assert d["n_frames"] == 0 and len(d["bad_frames"]) == 6 and d["mean"]["class_accuracy"] is None
    assert "Frames left out" in (tmp_path / "none" / "report.md").read_text()
    for extra, expect in ((["--max-frames", "-1"], "--max-frames"), (["--max-frames", "0"], "--max-frames"),
                          (["--out", str(rgbs[0])], "not a folder")):
        assert main(base + ["--out", str(tmp_path / "x")] + extra) == 2
        err = capsys.readouterr().err
        assert expect in err
        _no_traceback(err)


@pytest.mark.slow
def test_train_skips_bad_frames_refuses_background_and_bad_options(tiny_dataset, tmp_path, capsys):
    from shmp.model import SHMP

    ds = _mini_dataset(tiny_dataset, tmp_path / "ds")
    base = ["train", "--data", str(ds), "--split", "all", "--preset", "tiny", "--n-segments", "60",
            "--crf-weight", "0.1", "--quiet"]
    for extra, expect in ((["--seed", "-1"], "--seed"), (["--max-frames-per-tool", "0"], "--max-frames-per-tool"),
                          (["--n-segments", "0"], "--n-segments"), (["--n-segments", "1000000000"], "--n-segments"),
                          (["--max-bad-frames", "-1"], "--max-bad-frames"), (["--jobs", "0"], "--jobs")):
        assert main(base + ["--out", str(tmp_path / "m.npz")] + extra) == 2
        err = capsys.readouterr().err
        assert expect in err, err
        _no_traceback(err)
    (tmp_path / "folder.npz").mkdir()
    assert main(base + ["--out", str(tmp_path / "folder.npz")]) == 2
    assert "is a folder" in capsys.readouterr().err
    # one bad frame: reported, skipped, listed in the model; more than --max-bad-frames: nothing trained
    bad = sorted(ds.glob("tools/*/*_depth.png"))[0]
    bad.write_bytes(cv2.imencode(".png", np.zeros((120, 160), np.uint16))[1].tobytes())
    assert main(base + ["--out", str(tmp_path / "none.npz"), "--max-bad-frames", "0"]) == 2
    err = capsys.readouterr().err
    assert "no valid reading" in err and "--max-bad-frames" in err
    assert not (tmp_path / "none.npz").exists()
    assert main(base + ["--out", str(tmp_path / "m.npz")]) == 1
    err = capsys.readouterr().err
    assert "skipped bad frame" in err and "1 bad frame(s) skipped" in err
    _no_traceback(err)
    skipped = SHMP.load(tmp_path / "m.npz").model_meta_["data"]["skipped_frames"]
    assert len(skipped) == 1 and "no valid reading" in skipped[0]["reason"]
    # only background labels: refused before training
    for lab in ds.glob("tools/*/*_label.mat"):
        scipy.io.savemat(lab, {"gt_label": np.zeros((120, 160), np.uint8)})
    assert main(base + ["--out", str(tmp_path / "bg.npz")]) == 2
    err = capsys.readouterr().err
    assert "labelled background" in err
    _no_traceback(err)
    assert not (tmp_path / "bg.npz").exists()


@pytest.mark.slow
@pytest.mark.subprocess
def test_inspect_exit_status_and_closed_pipe(tiny_dataset, tmp_path, capsys):
    ds = _mini_dataset(tiny_dataset, tmp_path / "ds")
    assert main(["inspect", str(ds), "--quiet"]) == 0
    assert main(["inspect", str(ds), "--max-frames", "0"]) == 2
    sorted(ds.glob("tools/*/*_rgb.jpg"))[0].write_bytes(b"")
    assert main(["inspect", str(ds), "--quiet"]) == 1
    assert "bad frames (1)" in capsys.readouterr().out
    for rgb in ds.glob("tools/*/*_rgb.jpg"):
        rgb.write_bytes(b"")
    assert main(["inspect", str(ds), "--quiet"]) == 2
    capsys.readouterr()
    # `shmp inspect DIR | head`: the reader goes away before shmp writes
    for extra in ([], ["--json", "-"]):
        p = subprocess.Popen([sys.executable, "-m", "shmp", "inspect", str(tiny_dataset), *extra],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, cwd=str(REPO))
        p.stdout.close()
        err = p.stderr.read().decode(errors="replace")
        assert p.wait(timeout=120) == 141, err
        assert err == "" or "Broken" not in err
        _no_traceback(err)


def test_model_file_checks_on_load(model_file, tmp_path):
    from shmp.model import SHMP

    for name, changes, expect in (
            ("segments", {"n_segments": 10**9}, "n_segments must be at most"),
            ("segments_float", {"n_segments": 1e9}, "n_segments must be a positive int"),
            ("features", {"features": "appearance"}, "the file says kinds"),
            ("features_encoder", {"features": "appearance", "kinds": ["rgb", "gray"]},
             "feature set does not match the encoder"),
            ("slic", {"slic_beta": -0.5}, "slic_beta"),
            ("C", {"C": 0.0}, "parameter C"),
            ("cv", {"cv": 1}, "cv must be"),
            ("crf_weight", {"crf_weight": -1.0}, "crf_weight")):
        with pytest.raises(ModelFileError, match=expect) as info:
            SHMP.load(_crafted_model(model_file, tmp_path / f"{name}.npz", **changes))
        assert f"{name}.npz" in str(info.value)
    SHMP.load(model_file)  # the untouched file loads


def test_discovery_names_are_stable(tmp_path):
    for rel in ("A/cam/f_rgb.jpg", "A/cam/f_depth.png", "B/cam/f_rgb.jpg", "B/cam/f_depth.png"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"0")
    both = {i.rgb: i.name for i in discover_inputs([tmp_path / "A", tmp_path / "B"])}
    alone = {i.rgb: i.name for i in discover_inputs([tmp_path / "B"])}
    assert len(set(both.values())) == 2
    assert alone[tmp_path / "B/cam/f_rgb.jpg"] == both[tmp_path / "B/cam/f_rgb.jpg"]
    assert all(n.startswith("f-") and len(n) == 12 for n in both.values())


def test_errors_name_the_file(tmp_path):
    from shmp.core.errors import ConfigError, DataError
    from shmp.io import Intrinsics
    from shmp.io.umd import atomic_write_bytes

    with pytest.raises(ConfigError, match="implausible"):
        Intrinsics(1e-300, 1.0, 0.0, 0.0).check()
    with pytest.raises(FrameError, match="x.jpg: implausible.*160x120"):
        Intrinsics(570.0, 570.0, -1e6, 60.0).check(160, 120, where="x.jpg")
    Intrinsics(570.0, 570.0, -200.0, 60.0).check(160, 120)  # a crop of a larger frame
    with pytest.raises(DataError, match="is a folder"):
        Intrinsics.from_json(tmp_path)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(DataError, match="cannot write") as info:
        atomic_write_bytes(blocker / "sub" / "out.json", b"{}")
    assert str(blocker) in str(info.value)
