"""Projections between robots: KEMA (numpy/scipy) and EDN (torch).

- :class:`ikt_ros.projection.kema.KEMA` maps N robots' features into one shared latent space
  (``fit(Xs, ys)``, ``transform(X, domain)``).
- :class:`ikt_ros.projection.edn.EDN` generates target-robot features from source-robot ones
  (``fit(X_source, y_source, X_target, y_target)``, ``transform(X_source)``).

Both follow scikit-learn's conventions: ``__init__`` only stores keyword arguments, learned
state ends in ``_``, misuse (not fitted, wrong shapes, bad labels) raises
:class:`ikt_ros.errors.ModelError` and a bad hyper-parameter :class:`ikt_ros.errors.ConfigError`.
Labels are strings, and ``""`` marks an unlabeled row. For the model bundle both offer
``get_params()`` (a JSON-able dict), ``to_arrays()`` (a dict of plain numpy arrays, no objects,
so npz with ``allow_pickle=False`` or safetensors can hold it) and the classmethod
``from_arrays(arrays, params)``.

This package does not import its submodules: ``import ikt_ros.projection.edn`` is the one place
torch is imported, so code that only needs KEMA never loads torch.
"""
