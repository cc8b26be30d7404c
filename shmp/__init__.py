"""shmp: superpixel hierarchical matching pursuit for tool-part affordances.

The pipeline, stage by stage (each a module):

``data`` -> ``geometry`` -> ``superpixels`` -> ``hmp`` (on ``sparse``) ->
``classify`` -> ``crf`` -> ``metrics``; ``model`` ties them into the
:class:`~shmp.model.SHMP` estimator.

References
----------
.. [1] A. Myers, C. L. Teo, C. Fermuller, Y. Aloimonos. "Affordance Detection of
   Tool Parts from Geometric Features." ICRA 2015.
"""

__version__ = "0.1.0"
