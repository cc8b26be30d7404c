"""Files opened and written without trusting what sits at their path.

What a command reads is opened as a regular file and read to a size limit;
what it writes never goes through a path that is not a regular file of its
own; JSON is parsed with a nesting and size limit, and only with finite
numbers:

* :func:`open_regular` / :func:`read_limited`: an input opened without
  blocking (``O_NONBLOCK``) and refused, by ``fstat``, when it is not a
  regular file (a FIFO, device, socket or folder), then read to at most
  ``limit`` bytes, refused when it holds more;
* :func:`check_write_target`: refuses an output path that exists and is not a
  regular file (a device, FIFO, socket, folder or symbolic link), so that a
  rename over it never replaces a device node or a link;
* :func:`open_lock_file`: a lock file opened with ``O_NOFOLLOW`` and refused
  unless it is a regular file with one link, so that writing a pid into it
  never empties another file;
* :func:`parse_json` / :func:`read_json`: JSON with at most
  :data:`JSON_MAX_DEPTH` levels of nesting and no NaN or infinite number;
* :func:`part_prefix` / :func:`stale_part`: temporary files
  (``.<name>.<host>-<pid>.<random>.part``) carry the identity of the
  process writing them, so that a command removes only those whose writer
  is gone, never the temporary file of another command still writing.

Every refusal is a :class:`~shmp.core.errors.DataError` (or the subclass a
caller names) that names the path and what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import socket
import stat
import time

import numpy as np

from shmp.core.errors import DataError

__all__ = [
    "JSON_MAX_BYTES",
    "JSON_MAX_DEPTH",
    "PART_SUFFIX",
    "check_write_target",
    "file_kind",
    "json_depth",
    "open_lock_file",
    "open_regular",
    "parse_json",
    "part_prefix",
    "read_json",
    "read_limited",
    "stale_part",
]

#: The most bytes :func:`read_json` reads (64 MiB).
JSON_MAX_BYTES = 64 << 20
#: The deepest nesting of arrays and objects that :func:`parse_json` accepts.
JSON_MAX_DEPTH = 100

#: Suffix of temporary files (``.<name>.<host>-<pid>.<random>.part``).
PART_SUFFIX = ".part"
#: Seconds after which a temporary file that names no writer (an older shmp's) counts as left behind.
UNTAGGED_PART_AGE = 3600.0

_O_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_O_NONBLOCK = getattr(os, "O_NONBLOCK", 0)
_O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, in words: ``"a regular file"``, ``"a FIFO (named pipe)"``, ..."""
    for test, words in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a folder"),
                        (stat.S_ISLNK, "a symbolic link"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                        (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                        (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return words
    return "not a regular file"


def open_regular(path, *, error=DataError) -> int:
    """Open ``path`` for reading as a regular file; return the file descriptor.

    The file is opened with ``O_NONBLOCK``, so a FIFO does not block, and
    refused by ``fstat`` unless it is a regular file (a symbolic link to a
    regular file is followed).

    Parameters
    ----------
    path : path-like
    error : type
        The :class:`DataError` subclass raised (e.g. ``FrameError``).

    Raises
    ------
    DataError
        Of class ``error``, naming ``path``: missing, unreadable, or not a
        regular file.
    """
    try:
        fd = os.open(path, os.O_RDONLY | _O_NONBLOCK | _O_CLOEXEC)
    except FileNotFoundError:
        raise error(path, "file not found") from None
    except OSError as e:
        raise error(path, f"cannot read: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
    except OSError as e:
        os.close(fd)
        raise error(path, f"cannot read: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        kind = file_kind(st.st_mode)
        raise error(path, "is a folder, not a file" if kind == "a folder" else
                    f"is {kind}, not a regular file; not read")
    return fd


def read_limited(path, limit: int, *, error=DataError, what: str = "file") -> bytes:
    """The bytes of the regular file ``path``, refused when it holds more than ``limit`` bytes.

    The size is checked with ``fstat`` before reading, and again while
    reading (at most ``limit + 1`` bytes are read), so a file that grows is
    refused too.

    Parameters
    ----------
    path : path-like
    limit : int
        The most bytes accepted.
    error : type
        The :class:`DataError` subclass raised.
    what : str
        What the file is, for the message (``"model file"``).

    Raises
    ------
    DataError
        Of class ``error``: as :func:`open_regular`, or the file is larger
        than ``limit``.
    """
    fd = open_regular(path, error=error)
    try:
        size = os.fstat(fd).st_size
        if size > limit:
            raise error(path, f"{what} is {size} bytes, above the limit of {limit} bytes; not read")
        chunks, got = [], 0
        while got <= limit:
            block = os.read(fd, min(1 << 24, limit + 1 - got))
            if not block:
                break
            chunks.append(block)
            got += len(block)
    except OSError as e:
        raise error(path, f"cannot read: {e.strerror or e}") from None
    finally:
        os.close(fd)
    if got > limit:
        raise error(path, f"{what} grew above the limit of {limit} bytes while being read; not read")
    return b"".join(chunks)


def check_write_target(path, *, error=DataError) -> None:
    """Refuse to replace ``path`` when it exists and is not a regular file.

    ``lstat`` is used, so a symbolic link is refused (the file it points to
    is never replaced through it, and the link is not replaced either), as
    are a folder, a FIFO, a socket and a device node. A missing path, or a
    regular file, passes.

    Raises
    ------
    DataError
        Of class ``error``, naming ``path`` and what it is.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as e:
        raise error(path, f"cannot write: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(path, f"exists and is {file_kind(st.st_mode)}, not a regular file; not replaced")


def open_lock_file(path, *, error=DataError):
    """Open (creating it) the lock file ``path`` for reading and writing; return a text file object.

    The file is opened with ``O_NOFOLLOW`` and ``O_NONBLOCK`` and never
    truncated here; it is refused, before anything is written, unless it is
    a regular file with a single link, so the pid that the holder writes into
    it can empty no other file.

    Raises
    ------
    DataError
        Of class ``error``, naming ``path``: a symbolic link, not a regular
        file, a file with other hard links, or it cannot be opened.
    """
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | _O_NOFOLLOW | _O_NONBLOCK | _O_CLOEXEC, 0o666)
    except OSError as e:
        try:
            is_link = os.path.islink(path)
        except OSError:
            is_link = False
        if is_link:
            raise error(path, "lock file is a symbolic link; not followed (remove it)") from None
        raise error(path, f"cannot create the lock file: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(path, f"lock file is {file_kind(st.st_mode)}, not a regular file; not used (remove it)")
        if st.st_nlink > 1:
            raise error(path, f"lock file has {st.st_nlink} hard links; not used (remove it)")
        return os.fdopen(fd, "r+", encoding="utf-8", errors="replace")
    except BaseException:
        os.close(fd)
        raise


_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def json_depth(data: bytes) -> int:
    """The deepest nesting of ``[`` and ``{`` in the JSON text ``data`` (brackets inside strings not counted)."""
    body = _JSON_STRING.sub(b'""', data)
    a = np.frombuffer(body, np.uint8)
    if a.size == 0:
        return 0
    step = (a == ord("[")).astype(np.int64) + (a == ord("{")) - (a == ord("]")) - (a == ord("}"))
    return int(np.cumsum(step).max(initial=0))


def _refuse_constant(name):
    raise ValueError(f"{name} is not a finite number")


def _finite_float(text):
    v = float(text)
    if not math.isfinite(v):
        raise ValueError(f"{text} is not a finite number")
    return v


def parse_json(data, path=None, *, error=DataError, what: str = "JSON", max_depth: int = JSON_MAX_DEPTH):
    """Parse the JSON text ``data``: nesting at most ``max_depth`` deep, every number finite.

    Parameters
    ----------
    data : bytes or str
        UTF-8 JSON text.
    path : path-like or None
        The file it came from, named in the error.
    error : type
        The :class:`DataError` subclass raised.
    what : str
        What the text is, for the message (``"manifest"``).
    max_depth : int

    Raises
    ------
    DataError
        Of class ``error``, naming ``path``: not UTF-8, not JSON, nested
        deeper than ``max_depth``, or holding ``NaN``, ``Infinity`` or a
        number beyond the float range (``1e400``).
    """
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else bytes(data)
    depth = json_depth(raw)
    if depth > max_depth:
        raise error(path, f"{what} is nested {depth} levels deep, above the limit of {max_depth}; not read")
    try:
        text = raw.decode("utf-8")
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)
    except UnicodeDecodeError as e:
        raise error(path, f"{what} is not UTF-8 text ({e})") from None
    except (ValueError, RecursionError) as e:
        raise error(path, f"{what} is not valid JSON: {e}") from None


def read_json(path, *, error=DataError, what: str = "JSON file", limit: int = JSON_MAX_BYTES,
              max_depth: int = JSON_MAX_DEPTH):
    """:func:`parse_json` of the regular file ``path``, read with :func:`read_limited` to ``limit`` bytes.

    Raises
    ------
    DataError
        Of class ``error``: as :func:`read_limited` and :func:`parse_json`.
    """
    return parse_json(read_limited(path, limit, error=error, what=what), path, error=error, what=what,
                      max_depth=max_depth)


def _host_tag() -> str:
    return hashlib.sha256(socket.gethostname().encode("utf-8", "surrogateescape")).hexdigest()[:8]


def part_prefix(name: str) -> str:
    """The name prefix of a temporary file for ``name`` written by this process: ``.<name>.<host>-<pid>.``.

    ``<host>`` is 8 hex digits of a hash of the host name, ``<pid>`` this
    process's id; ``tempfile.mkstemp`` adds a random part and
    :data:`PART_SUFFIX`.
    """
    return f".{name}.{_host_tag()}-{os.getpid()}."


_TAG = re.compile(r"(?P<host>[0-9a-f]{8})-(?P<pid>[0-9]{1,10})")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True
    return True


def stale_part(path, *, untagged_age: float = UNTAGGED_PART_AGE) -> bool:
    """Whether the temporary file ``path`` was left behind by a writer that is gone.

    A name of :func:`part_prefix`'s form is stale when it names this host
    and a process that no longer runs (one of another host is never stale
    here); a ``.<name>.<random>.part`` that names no writer (written by an
    older shmp) is stale once it is ``untagged_age`` seconds old. Anything
    else, or a path that is not a regular file, is not stale.
    """
    name = os.path.basename(os.fspath(path))
    if not (name.startswith(".") and name.endswith(PART_SUFFIX)):
        return False
    try:
        st = os.lstat(path)
    except OSError:
        return False
    if not stat.S_ISREG(st.st_mode):
        return False
    fields = name[1:-len(PART_SUFFIX)].rsplit(".", 2)
    m = _TAG.fullmatch(fields[1]) if len(fields) == 3 else None
    if m is None:
        return time.time() - st.st_mtime > untagged_age
    return m.group("host") == _host_tag() and not _pid_alive(int(m.group("pid")))
