"""``make real``: how well shmp labels real RGB-D frames of tools it never saw.

The real-data benchmark. The UMD dataset itself cannot be shipped, so shmp
carries real labelled frames of it (``shmp/resources/real_sample``: one frame of
each of the 47 training tools of ``category_split``, native-resolution crops
around the tool). Each real frame is scored by models that never saw its
tool, in any dataset:

1. the HMP dictionaries are learned on the synthetic dataset only, so they
   never see a real frame;
2. the real tools are dealt into ``folds`` groups (sorted names, round
   robin); for each group, models are trained without the group's tools —
   neither their real frames nor the synthetic frames of the same tool name
   — and score the group's real frames;
3. training sets are compared: ``synthetic`` only, ``real`` only (the
   other groups' real frames), ``both`` (synthetic + real in one model),
   ``recal`` (the synthetic model, its temperature refitted on the other
   groups' real frames: :meth:`shmp.model.SHMP.recalibrate`),
   ``both-recal`` (the ``both`` model, its temperature refitted so),
   ``nested`` (the headline: each fold's synthetic data generated with
   part ranges computed from its training frames,
   :mod:`shmp.experiments.real.nested`, temperature as ``recal``) and
   ``optimistic`` (the same, part ranges from every real frame); each
   trains "All" and "All + CRF" (the thesis's best models, sections 2.7 and
   3.6) and, with ``--method srf`` or ``both``, the structured random forest
   of section 3.4 ("SRF", :class:`shmp.srf.SRFDetector`, the features of
   section 3.3) on the same frames with the same weights;
4. ``--method cnn`` scores the affordance CNN of section 3.5 instead
   (:mod:`shmp.experiments.real.cnn`): one base network trained on
   synthetic frames of tools no real frame shows, fine-tuned (``both``)
   and recalibrated inside each fold.

Scores are those of chapter 3 on whole frames (``protocol="full"``): F^w,
R^w, Kendall tau and class accuracy per affordance, beside the thesis's
S-HMP, SRF and CNN figures of Table 3.3 (trained on about 8,000 real
frames), with the one-hot maps' F^w beside the probability maps' and
bootstrap intervals over tools; every method is scored by the same
:class:`~shmp.evaluation.Evaluation`. The report
also gives the held-out negative log-likelihood of the probability maps and
their reliability diagram (are they as confident as they are right?), and a
picture of real predictions.

Run ``python -m shmp.experiments.real --help`` for the options.
"""

# By topic: settings (modes, methods, RealSettings), data (tool folds, augmented copies, the frames'
# features), fold (the training sets and scores of one fold), run (run_real), report (metrics.json,
# report.md, tables and figures), cli (main). The docstring above is the command line's description.

from shmp.experiments.real.cli import main
from shmp.experiments.real.data import augmented_dataset, tool_folds
from shmp.experiments.real.fold import align_moments
from shmp.experiments.real.report import THESIS_SRF_TABLE_33, THESIS_TABLE_33
from shmp.experiments.real.run import run_real
from shmp.experiments.real.settings import DEFAULT_VIEWS, METHODS, MODES, RECAL_MODES, SRF_NAME, RealSettings
from shmp.resources import REAL_SAMPLE

__all__ = ["DEFAULT_VIEWS", "METHODS", "MODES", "RECAL_MODES", "REAL_SAMPLE", "SRF_NAME", "THESIS_SRF_TABLE_33",
           "THESIS_TABLE_33", "RealSettings", "align_moments", "augmented_dataset", "main", "run_real", "tool_folds"]
