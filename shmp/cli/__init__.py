"""The ``shmp`` command line: one module per command.

Each command is a module of this package with ``add_arguments(parser)`` and
``run(args) -> int``; :data:`COMMANDS` lists them by name, and a command's
module is imported only when that command is asked for, so ``shmp --help`` starts
without importing numba or scikit-learn.

- ``shmp generate``: :mod:`shmp.cli.generate` (synthetic dataset);
- ``shmp inspect``: :mod:`shmp.cli.inspect` (dataset summary);
- ``shmp train``: :mod:`shmp.cli.train` (a model on the training side of a split);
- ``shmp predict``: :mod:`shmp.cli.predict` (batch inference);
- ``shmp evaluate``: :mod:`shmp.cli.evaluate` (scores on the test side of a split).

Exit status, the same for every command:

- 0: all good;
- 1: some items (frames) failed, the rest were done; the failures are
  reported (``predict``: ``errors.json``, ``failures.txt``; ``evaluate``:
  ``metrics.json`` and ``report.md``; ``train``: skipped frames in the
  model's data manifest; ``inspect``: the bad frames of the summary);
- 2: nothing usable: a bad option, model file, input or output folder (a
  :class:`~shmp.core.errors.ShmpError`, or argparse's usage message), or every
  item failed; the message names the file or option, never a traceback;
- 130: interrupted (SIGINT, Ctrl-C); 143: terminated (SIGTERM); 129: hung
  up (SIGHUP, the terminal closed), which ends a command as SIGTERM does;
  141: the reader of standard output went away (``shmp inspect DIR | head``),
  which ends the command quietly.

A command started with standard input, output or error closed (``>&-``,
``2>&-``) runs as with them pointed at ``/dev/null``: the outcome and the
reports are the same, and no file it opens takes their place. The
environment (``SHMP_MAX_PIXELS``) is checked once, before any work, and a
bad value ends the command with status 2 naming the variable. Whatever ends a command, its worker processes
  end with it (:mod:`shmp.core.lifetime`), and ``predict`` / ``evaluate`` still
  write their reports of what was done.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading

from shmp import __version__
from shmp.core.errors import ConfigError, ShmpError
from shmp.core.lifetime import PARENT_ENV, start_guardian
from shmp.core.options import MAX_PIXELS_ENV, max_pixels_from_env

__all__ = ["COMMANDS", "build_parser", "main"]

#: Command name -> (module with ``add_arguments`` and ``run``, one-line help).
COMMANDS: dict[str, tuple[str, str]] = {
    "generate": ("shmp.cli.generate", "write a synthetic RGB-D tool dataset in the UMD layout"),
    "inspect": ("shmp.cli.inspect", "summarise a dataset folder in the UMD layout"),
    "train": ("shmp.cli.train", "train an S-HMP model on the training side of a split"),
    "predict": ("shmp.cli.predict", "batch inference over UMD folders, RGB-D pairs or single files"),
    "evaluate": ("shmp.cli.evaluate", "score a model on the test side of a split"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``shmp`` parser.

    Parameters
    ----------
    only : str or None
        Import and set up the options of this command alone (the others get
        their one-line help only); None sets up every command.
    """
    parser = argparse.ArgumentParser(
        prog="shmp",
        description="Superpixel hierarchical matching pursuit (S-HMP): tool-part affordances in RGB-D images.",
    )
    parser.add_argument("--version", action="version", version=f"shmp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if only is None or name == only:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(run=module.run)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread so that ``finally`` blocks run (reports, workers stopped).

    ``signum`` is the signal received.
    """

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(signum)
        self.signum = int(signum)


def _on_sigterm(signum, frame):
    raise Terminated(signum)


#: The signals that end a command as SIGTERM does, with their exit status and name.
_ENDING_SIGNALS = {signal.SIGTERM: (143, "terminated (SIGTERM)")}
if hasattr(signal, "SIGHUP"):
    _ENDING_SIGNALS[signal.SIGHUP] = (129, "hung up (SIGHUP)")


def _reopen_closed_streams() -> None:
    """Point a closed standard stream (fd 0, 1 or 2) at ``/dev/null`` and give Python a stream object for it.

    Otherwise the first file the command opens would take the closed
    descriptor and receive what is printed, and ``sys.stdout`` /
    ``sys.stderr`` would be None.
    """
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            try:
                null = os.open(os.devnull, os.O_RDWR)
            except OSError:
                continue
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
    for name, fd, mode in (("stdin", 0, "r"), ("stdout", 1, "w"), ("stderr", 2, "w")):
        if getattr(sys, name) is None:
            try:
                setattr(sys, name, open(fd, mode, closefd=False, errors="backslashreplace"))
            except OSError:
                pass


def _quiet_stdout() -> None:
    """Point standard output at /dev/null, so the exit flush after a closed pipe says nothing."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _streams_tolerant() -> None:
    """Print file names that are not UTF-8 (escaped) instead of failing on them."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):
            pass


def main(argv=None) -> int:
    """Run ``shmp`` with ``argv`` (default ``sys.argv[1:]``); return the exit code (see the module docstring)."""
    _reopen_closed_streams()
    argv = list(sys.argv[1:] if argv is None else argv)
    name = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=name if name in COMMANDS else "")
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version (0) or a usage error (2), already printed
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    if args.command is None:
        parser.print_help()
        return 0


    _streams_tolerant()
    if getattr(args, "max_pixels", None) is None:
        try:  # once, before any work, not once per frame
            max_pixels_from_env()
        except ConfigError as e:
            print(f"shmp {args.command}: error: {e}", file=sys.stderr)
            return 2
    saved_env = {k: os.environ.get(k) for k in (PARENT_ENV, MAX_PIXELS_ENV)}
    os.environ[PARENT_ENV] = str(os.getpid())  # workers end with this process (shmp.core.runtime)
    guardian = start_guardian()
    normal_end = True
    old_handlers = {}
    if threading.current_thread() is threading.main_thread():
        old_handlers = {sig: signal.signal(sig, _on_sigterm) for sig in _ENDING_SIGNALS}
    try:
        rc = int(args.run(args) or 0)
        sys.stdout.flush()
        return rc
    except ShmpError as e:
        print(f"shmp {args.command}: error: {e}", file=sys.stderr)
        return 2
    except Terminated as e:
        normal_end = False
        rc, what = _ENDING_SIGNALS.get(e.signum, _ENDING_SIGNALS[signal.SIGTERM])
        print(f"shmp {args.command}: {what}", file=sys.stderr)
        return rc
    except KeyboardInterrupt:
        normal_end = False
        print(f"shmp {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        _quiet_stdout()
        return 141
    except MemoryError:
        print(f"shmp {args.command}: error: out of memory (try --max-pixels, fewer --jobs, or smaller inputs)",
              file=sys.stderr)
        return 2
    except OSError as e:  # e.g. a disk that filled up while writing results
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"shmp {args.command}: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except BaseException:
        normal_end = False
        raise
    finally:
        if guardian is not None:  # after an interruption it cleans up once this process is gone
            guardian.release(normal=normal_end)
        for sig, old in old_handlers.items():
            if old is not None:
                signal.signal(sig, old)
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
