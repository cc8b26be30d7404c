"""shmp.core.files: what sits at a path is never trusted; and the option checks beside it (shmp.core.options)."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import pytest

from shmp.core.cluster import check_scheduler_address
from shmp.core.errors import ConfigError, DataError, FrameError
from shmp.core.files import (
    PART_SUFFIX,
    check_write_target,
    json_depth,
    open_lock_file,
    parse_json,
    part_prefix,
    read_json,
    read_limited,
    stale_part,
)
from shmp.core.options import MAX_PIXELS_ENV, max_pixels_from_env, memory_bytes, memory_value, seed_value
from shmp.io.multi import check_weights

posix_only = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")


def _returns_within(fn, seconds=5.0):
    """Run ``fn`` in a thread; its exception or result, failing the test when it blocks."""
    box = {}

    def target():
        try:
            box["result"] = fn()
        except BaseException as e:  # noqa: BLE001 - handed to the test
            box["error"] = e

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"{fn} blocked for {seconds} s"
    return box


@posix_only
def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "x_rgb.jpg"
    os.mkfifo(fifo)
    box = _returns_within(lambda: read_limited(fifo, 100, error=FrameError))
    assert isinstance(box.get("error"), FrameError)
    assert str(fifo) in str(box["error"]) and "FIFO" in str(box["error"])


def test_read_limited_refuses_a_file_above_the_limit_and_a_folder(tmp_path):
    f = tmp_path / "big.bin"
    f.write_bytes(b"x" * 101)
    with pytest.raises(DataError, match="101 bytes, above the limit of 100"):
        read_limited(f, 100)
    assert read_limited(f, 101) == b"x" * 101
    with pytest.raises(DataError, match="is a folder"):
        read_limited(tmp_path, 100)
    with pytest.raises(DataError, match="file not found"):
        read_limited(tmp_path / "missing", 100)


def test_a_symlink_to_a_device_is_refused_by_stat(tmp_path):
    link = tmp_path / "frame_rgb.jpg"
    link.symlink_to("/dev/zero")
    with pytest.raises(FrameError, match="character device"):
        read_limited(link, 1 << 30, error=FrameError)


@posix_only
def test_write_target_that_is_not_a_regular_file_is_refused(tmp_path):
    from shmp.io.umd import atomic_write_bytes

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    link = tmp_path / "link.json"
    link.symlink_to(victim)
    folder = tmp_path / "folder"
    folder.mkdir()
    for target, kind in ((fifo, "FIFO"), (link, "symbolic link"), (folder, "folder")):
        with pytest.raises(DataError, match=kind):
            check_write_target(target)
        with pytest.raises(DataError, match=kind):
            atomic_write_bytes(target, b"new")
    assert os.path.islink(link) and victim.read_text() == "precious"
    assert fifo.is_fifo() and folder.is_dir()
    assert not list(tmp_path.glob("*" + PART_SUFFIX)) and not list(tmp_path.glob(".*" + PART_SUFFIX))
    atomic_write_bytes(tmp_path / "ok.txt", b"ok")  # a missing or regular target is written
    atomic_write_bytes(tmp_path / "ok.txt", b"ok2")
    assert (tmp_path / "ok.txt").read_bytes() == b"ok2"


def test_lock_file_is_never_followed_or_shared(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    link = tmp_path / ".shmp.lock"
    link.symlink_to(victim)
    with pytest.raises(DataError, match="symbolic link"):
        open_lock_file(link)
    hard = tmp_path / ".hard.lock"
    os.link(victim, hard)
    with pytest.raises(DataError, match="hard links"):
        open_lock_file(hard)
    assert victim.read_text() == "precious"
    with open_lock_file(tmp_path / ".fresh.lock") as f:
        f.write("1\n")
    assert (tmp_path / ".fresh.lock").read_text() == "1\n"


def test_output_lock_through_a_symlink_changes_nothing(tmp_path):
    from shmp.outputs.batch import OutputLock

    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".shmp.lock").symlink_to(victim)
    with pytest.raises(DataError, match="--out: lock file is a symbolic link"):
        OutputLock(out).acquire()
    assert victim.read_text() == "precious"


def test_temporary_files_are_stale_only_when_their_writer_is_gone(tmp_path):
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        mine = part_prefix("m.npz")
        assert mine.startswith(".m.npz.") and mine.endswith(f"-{os.getpid()}.")
        host = mine.split(".")[-2].split("-")[0]
        files = {
            "live": tmp_path / f".m.npz.{host}-{live.pid}.abc{PART_SUFFIX}",
            "dead": tmp_path / f".m.npz.{host}-{dead.pid}.abc{PART_SUFFIX}",
            "other host": tmp_path / f".m.npz.00000000-{dead.pid}.abc{PART_SUFFIX}",
            "untagged new": tmp_path / f".m.npz.abc{PART_SUFFIX}",
            "untagged old": tmp_path / f".x.png.abc{PART_SUFFIX}",
            "not ours": tmp_path / f"keep{PART_SUFFIX}",
        }
        if host == "00000000":
            files.pop("other host")
        for p in files.values():
            p.write_bytes(b"half")
        old = time.time() - 7200
        os.utime(files["untagged old"], (old, old))
        stale = {k for k, p in files.items() if stale_part(p)}
        assert stale == {"dead", "untagged old"}
    finally:
        live.kill()
        live.wait()


def test_json_depth_size_and_finite_numbers(tmp_path):
    assert json_depth(b'{"a": [1, {"b": "[[[[{{{"}]}') == 3
    deep = b"[" * 100_000 + b"]" * 100_000
    with pytest.raises(DataError, match="nested 100000 levels deep"):
        parse_json(deep, "x.json")
    for text in (b'{"fx": NaN}', b'{"fx": Infinity}', b'{"fx": -Infinity}', b'{"fx": 1e400}'):
        with pytest.raises(DataError, match="not a finite number"):
            parse_json(text, "x.json")
    with pytest.raises(DataError, match="not UTF-8"):
        parse_json(b'{"a": "\xff"}', "x.json")
    assert parse_json(b'{"a": [1.5, 2, "NaN"]}') == {"a": [1.5, 2, "NaN"]}
    f = tmp_path / "m.json"
    f.write_bytes(b" " * 200)
    with pytest.raises(DataError, match="above the limit of 100 bytes"):
        read_json(f, limit=100)


def test_sizes_seeds_pixels_and_weights_checked_with_their_names(monkeypatch):
    for bad in ("1e400GB", "1e400", "2e18"):
        with pytest.raises(ConfigError, match="at most 1e18"):
            memory_bytes(bad)
    assert memory_bytes("4GB") == 4 * 10**9
    with pytest.raises(argparse.ArgumentTypeError, match="0 .. 4294967295"):
        seed_value("99999999999999999999")
    assert seed_value("7") == 7
    for raw in ("1e400", "abc", "-1", "1e300", "nan", "0.5"):
        monkeypatch.setenv(MAX_PIXELS_ENV, raw)
        with pytest.raises(ConfigError, match=f"{MAX_PIXELS_ENV} must be .* got '{raw}'"):
            max_pixels_from_env()
    monkeypatch.setenv(MAX_PIXELS_ENV, "2e7")
    assert max_pixels_from_env() == 20_000_000
    with pytest.raises(ConfigError, match="--data-weight must lie in 1e-06 .. 1e"):
        check_weights(["1e-320"], 1, "--data-weight")


def test_memory_from_the_environment_is_named_by_it(monkeypatch):
    from shmp.core.options import add_memory

    monkeypatch.setenv("SHMP_MEMORY", "1e400GB")
    p = argparse.ArgumentParser()
    add_memory(p)
    with pytest.raises(argparse.ArgumentTypeError, match="SHMP_MEMORY: must be at most"):
        memory_value(p.get_default("memory"))


def test_a_garbage_scheduler_is_refused_in_seconds():
    pytest.importorskip("distributed")
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match="--scheduler: 'garbage' is not a Dask scheduler address"):
        check_scheduler_address("garbage")
    with pytest.raises(ConfigError, match="--scheduler: cannot reach"):
        check_scheduler_address("tcp://127.0.0.1:9", timeout=2)
    assert time.monotonic() - t0 < 10
