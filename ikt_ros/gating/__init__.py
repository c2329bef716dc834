"""Per-context gating of recognisers (the ``gated`` transfer method).

:mod:`ikt_ros.gating.gate` decides convex weights from training-time evidence;
:mod:`ikt_ros.gating.model` trains the candidates and answers like a transfer model;
:mod:`ikt_ros.gating.support` says which classes the target's objects let that evidence test.
"""
