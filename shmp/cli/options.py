"""Options that several ``shmp`` commands share, spelled one way.

``--jobs N`` (worker processes) and ``--quiet`` (no progress bar; also
spelled ``--no-progress``) mean the same on every command.
"""

from __future__ import annotations

__all__ = ["add_jobs", "add_quiet"]


def add_jobs(parser, help_text: str = "worker processes (default 1)") -> None:
    """``--jobs N``: worker processes, default 1."""
    parser.add_argument("--jobs", type=int, default=1, metavar="N", help=help_text)


def add_quiet(parser) -> None:
    """``--quiet`` / ``--no-progress``: no progress bar (``args.quiet``)."""
    parser.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true", help="no progress bar")
