"""Quality checks of the synthetic data against the real frames; read the generator, never imported by it.

- :mod:`~shmp.synthetic.qa.calibration`: depth, colour and registration
  statistics of real and generated crops (``python -m shmp.synthetic.qa.calibration``);
- :mod:`~shmp.synthetic.qa.parts`: part lengths, widths, heights and areas,
  real against generated, per category;
- :mod:`~shmp.synthetic.qa.sheets`: contact sheets to judge the data at a glance.
"""
