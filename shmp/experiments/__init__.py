"""Experiments: evaluation protocols, runners, caching and reports.

- :mod:`shmp.experiments.protocol`: the ``authors`` and ``full`` evaluation
  protocols and the :class:`~shmp.experiments.protocol.Evaluation`
  accumulator that turns per-frame predictions into ``metrics.json``;
- :mod:`shmp.experiments.report`: plots (bar charts in the layout of the
  thesis figures, confusion matrices, label overlays) and Markdown tables.
"""

from shmp.experiments.protocol import PROTOCOLS, Evaluation, Protocol, get_protocol, prepare

__all__ = ["Protocol", "PROTOCOLS", "get_protocol", "prepare", "Evaluation"]
