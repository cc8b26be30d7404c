"""``python -m shmp.experiments.real``: run the real-data benchmark (:func:`shmp.experiments.real.main`)."""

from shmp.experiments.real.cli import main

raise SystemExit(main())
