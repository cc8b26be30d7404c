"""An output folder that a batch can be left running in: checks, lock, records, reports.

``shmp predict`` (and, for their folders and files, ``shmp evaluate`` and
``shmp train``) use these pieces:

* :func:`prepare_output_dir` / :func:`check_output_file`: the ``--out``
  folder or file is checked (created, a folder, writable) before any work.
* :class:`OutputLock`: one command at a time per output folder (or model
  file): an exclusive ``flock`` on a lock file, released when the command
  ends however it ends (the kernel drops it with the process), so a second
  run waits for it (``--wait``) or refuses with a message naming the pid
  that holds it.
  The lock file is opened with ``O_NOFOLLOW`` and used only when it is a
  regular file with one link (:func:`shmp.core.files.open_lock_file`): one
  that is a symbolic link, a FIFO or a device is refused, never written.
* :func:`remove_stale_parts`: the ``.<name>.<host>-<pid>.<random>.part``
  temporary files of :func:`shmp.io.umd.atomic_write_bytes` whose writer is
  gone (:func:`shmp.core.files.stale_part`), removed under the lock; those of
  a live process (another command writing into the same folder under its
  own lock, such as ``shmp train --out DIR/m.npz``) are left alone.
* Frame records (:func:`frame_record`, :func:`record_problem`): beside each
  frame's outputs, ``<name>_record.json`` holds the SHA-256 of the model
  (its content hash), of every input file, the settings that shape the
  outputs, and of every output file. It is written last; a rerun redoes a
  frame whose record is missing, differs from what this run would write, or
  whose files do not match their hashes.
* :func:`write_reports`: ``summary.json``, ``errors.json`` and
  ``failures.txt``, each written atomically and on its own, so one that
  cannot be written does not take the others with it.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

from shmp.core.errors import DataError, ShmpError
from shmp.core.files import PART_SUFFIX, check_write_target, open_lock_file, read_json, read_limited, stale_part
from shmp.io.umd import atomic_write_bytes

try:
    import fcntl
except ImportError:  # not POSIX: output folders are not locked
    fcntl = None

__all__ = [
    "RECORD_SUFFIX",
    "RECORD_FORMAT",
    "RECORD_VERSION",
    "LOCK_NAME",
    "prepare_output_dir",
    "check_output_file",
    "OutputLock",
    "remove_stale_parts",
    "file_sha256",
    "frame_record",
    "read_record",
    "record_problem",
    "write_json",
    "write_reports",
]

#: Suffix of a frame's record beside its outputs.
RECORD_SUFFIX = "_record.json"
#: ``format`` field of a frame record.
RECORD_FORMAT = "shmp-predict-record"
#: Bumped when the record's fields change meaning; a record of another version is redone.
RECORD_VERSION = 1
#: Lock file of an output folder.
LOCK_NAME = ".shmp.lock"


def prepare_output_dir(path, option: str = "--out") -> Path:
    """Create the output folder ``path`` if needed and check that it can be written.

    Raises
    ------
    DataError
        Naming the folder and the option: it exists and is not a folder,
        cannot be created, or a file cannot be written in it.
    """
    p = Path(path)
    if str(path) == "":
        raise DataError(None, f"{option}: give a folder")
    if p.exists() and not p.is_dir():
        raise DataError(p, f"{option}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DataError(p, f"{option}: cannot create the folder: {e.strerror or e}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".shmp-probe-", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise DataError(p, f"{option}: cannot write in this folder: {e.strerror or e}") from None
    return p


def check_output_file(path, option: str = "--out") -> Path:
    """Check that the output file ``path`` can be written (its folder is created).

    Raises
    ------
    DataError
        ``path`` is a folder, exists and is not a regular file (a device,
        FIFO, socket or symbolic link: :func:`shmp.core.files.check_write_target`),
        or its folder cannot be created or written.
    """
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise DataError(None if str(path) == "" else p, f"{option}: give a file name")
    if p.is_dir():
        raise DataError(p, f"{option}: is a folder; give a file name")
    try:
        check_write_target(p)
    except DataError as e:
        raise DataError(p, f"{option}: {e.problem}") from None
    prepare_output_dir(p.parent, option)
    return p


class OutputLock:
    """One ``shmp`` command at a time per output folder or file.

    Parameters
    ----------
    folder : path-like
        The output folder (it must exist).
    name : str
        Lock file inside it; default :data:`LOCK_NAME` (``train`` locks
        ``.<model file>.lock`` so models in one folder do not block each other).
    wait : bool
        Wait for the holder to finish instead of refusing.
    command : str
        What is written in the lock file for a second run's message.
    option : str
        The option named in the refusal.

    Notes
    -----
    ``fcntl.flock``: the lock belongs to the open file, which worker
    processes do not inherit, and the kernel releases it when the process
    ends, even by SIGKILL, so no stale lock is ever left (a killed holder
    leaves the file; the next run locks and removes it). The holder removes
    the file as it lets go, and a run that locked a removed file tries
    again on the new one. Use as a context manager.
    """

    def __init__(self, folder, name: str = LOCK_NAME, wait: bool = False, command: str = "shmp",
                 option: str = "--out"):
        self.folder = Path(folder)
        self.path = self.folder / name
        self.wait = wait
        self.command = command
        self.option = option
        self._file = None

    def _holder(self) -> str:
        try:
            text = read_limited(self.path, 4096).decode("utf-8", "replace").strip()
        except DataError:
            return "another shmp command"
        return f"another shmp command (pid {text})" if text else "another shmp command"

    def acquire(self) -> "OutputLock":
        """Take the lock, waiting (``wait``) or raising :class:`DataError` when it is held."""
        if fcntl is None:  # not POSIX: no lock
            return self
        told = False
        while True:
            try:
                f = open_lock_file(self.path)
            except DataError as e:
                raise DataError(self.path, f"{self.option}: {e.problem}") from None
            try:
                try:
                    fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    holder = self._holder()
                    if not self.wait:
                        raise DataError(self.folder, f"{self.option}: {holder} is writing here; wait for it to "
                                                     "end, pass --wait to queue behind it, or choose another "
                                                     f"{self.option}") from None
                    if not told:
                        print(f"{self.command}: {self.folder}: {holder} is writing here; waiting for it to end",
                              file=sys.stderr)
                        told = True
                    fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            except OSError as e:
                f.close()
                raise DataError(self.path, f"{self.option}: cannot lock: {e.strerror or e}") from None
            except BaseException:
                f.close()
                raise
            # the holder before us removes the file as it lets go: lock the file that is there now
            try:
                same = os.path.samestat(os.fstat(f.fileno()), os.lstat(self.path))
            except OSError:
                same = False
            if same:
                break
            f.close()
        try:
            f.seek(0)
            f.truncate()
            f.write(f"{os.getpid()}: {self.command}\n")
            f.flush()
        except OSError:
            pass  # the lock holds; only the message for others is lost
        self._file = f
        return self

    def release(self) -> None:
        """Give the lock back and remove the lock file (a waiting run then locks a new one)."""
        if self._file is not None:
            try:
                os.unlink(self.path)
            except OSError:
                pass
            self._file.close()  # closing drops the flock
            self._file = None

    def __enter__(self) -> "OutputLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def remove_stale_parts(folder, prefix: str = "") -> list:
    """Remove the temporary ``.<prefix>*.part`` files in ``folder`` whose writer is gone.

    Only :func:`shmp.core.files.stale_part` files are removed: those naming
    a process of this host that no longer runs, and untagged ones over an
    hour old. The temporary file of a live process, whichever command it
    runs and whichever lock it holds, is kept. Returns the paths removed.
    """
    removed = []
    for p in Path(folder).glob(f".{prefix}*{PART_SUFFIX}"):
        try:
            if stale_part(p):
                p.unlink()
                removed.append(p)
        except OSError:
            pass
    return removed


def file_sha256(path) -> str | None:
    """SHA-256 (hex) of a file's bytes; None when it cannot be read."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


def frame_record(name: str, model: dict, inputs: dict, settings: dict, outputs: dict, **extra) -> dict:
    """The record of one frame's outputs (``<name>_record.json``).

    Parameters
    ----------
    name : str
        The frame's output name.
    model : dict
        ``{"sha256": content hash}`` of the model file.
    inputs : dict
        Per input kind (``rgb``, ``depth``): ``{"path": str, "sha256": str}``.
    settings : dict
        What else shapes the outputs (intrinsics, dtype, shmp version).
    outputs : dict
        Per output kind: ``{"file": file name, "sha256": str}``.
    **extra
        Informational fields, never compared (e.g. ``seconds``).
    """
    rec = {"format": RECORD_FORMAT, "version": RECORD_VERSION, "name": name, "model": model, "inputs": inputs,
           "settings": settings, "outputs": outputs}
    rec.update(extra)
    return rec


def read_record(path) -> dict | None:
    """A frame record, or None when it is missing or not a valid record.

    Read with :func:`shmp.core.files.read_json` (a regular file of at most
    1 MiB, nesting and numbers bounded), so a damaged record only makes its
    frame be redone.
    """
    try:
        rec = read_json(path, what="frame record", limit=1 << 20)
    except DataError:
        return None
    return rec if isinstance(rec, dict) else None


def record_problem(record, expected: dict, folder, kinds) -> str | None:
    """Why a frame must be redone, or None when its outputs are current and intact.

    Parameters
    ----------
    record : dict or None
        What :func:`read_record` found.
    expected : dict
        The ``model``, ``inputs`` and ``settings`` this run would record.
    folder : path-like
        Where the outputs are.
    kinds : iterable of str
        The output kinds that must be listed and verify.
    """
    if record is None:
        return "no record"
    if record.get("format") != RECORD_FORMAT or record.get("version") != RECORD_VERSION:
        return "record of another format"
    for key in ("model", "inputs", "settings"):
        if record.get(key) != expected.get(key):
            return f"{key} changed"
    outputs = record.get("outputs")
    if not isinstance(outputs, dict):
        return "record lists no outputs"
    for kind in kinds:
        entry = outputs.get(kind)
        if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
            return f"record lists no {kind} output"
        name = entry["file"]
        if "/" in name or name.startswith("."):
            return f"record names an odd file {name!r}"
        if file_sha256(Path(folder) / name) != entry.get("sha256"):
            return f"{name} missing or altered"
    return None


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON atomically (non-UTF-8 file names escaped)."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1, ensure_ascii=True, allow_nan=False) + "\n").encode("ascii"))


def write_reports(folder, summary: dict, failures: list) -> list:
    """``summary.json``, ``errors.json`` and ``failures.txt`` of a batch; what could not be written.

    Parameters
    ----------
    folder : path-like
    summary : dict
        Written as ``summary.json``.
    failures : list of dict
        ``{"input", "stem", "name", "error"}`` each: ``errors.json`` (always, ``[]``
        when nothing failed) and ``failures.txt`` (one ``input<TAB>error``
        line each, a tab inside a field written ``\\t``; removed when nothing
        failed).

    Returns
    -------
    list of str
        One message per report that could not be written (each is tried).
    """
    folder = Path(folder)
    problems = []
    for fname, obj in (("errors.json", failures), ("summary.json", summary)):
        try:
            write_json(folder / fname, obj)
        except (ShmpError, OSError, ValueError) as e:
            problems.append(f"{folder / fname}: {e}")
    txt = folder / "failures.txt"
    try:
        if failures:
            lines = "".join(f"{_one_line(f['input'])}\t{_one_line(f['error'])}\n" for f in failures)
            atomic_write_bytes(txt, lines.encode("utf-8", "surrogateescape"))
        elif txt.exists():
            txt.unlink()
    except (ShmpError, OSError, UnicodeError) as e:
        problems.append(f"{txt}: {e}")
    return problems


def _one_line(text) -> str:
    """``text`` as one ``failures.txt`` field: line breaks made spaces, tabs written ``\\t``."""
    return " ".join(str(text).splitlines()).replace("\t", "\\t")
