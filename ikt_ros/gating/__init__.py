"""Per-context gating of recognisers (the ``gated`` transfer method).

:mod:`ikt_ros.gating.gate` decides convex weights from training-time evidence;
:mod:`ikt_ros.gating.model` trains the candidates and answers like a transfer model.
"""
