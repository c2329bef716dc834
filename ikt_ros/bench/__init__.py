"""``ikt bench``: measurements of the hot paths against the targets of BENCHMARKS.md.

One module per measurement; each exposes ``measure(quick: bool, ...) -> dict`` returning the flat
JSON keys it owns (and a ``details`` sub-dictionary), and imports nothing heavy at import time:

- :mod:`~ikt_ros.bench.latency`: per-trial feature extraction and bundle prediction (one core);
- :mod:`~ikt_ros.bench.replay`: offline replay speed of a simulated session;
- :mod:`~ikt_ros.bench.kema`: KEMA fit time vs samples, exact and Nystroem, and accuracy;
- :mod:`~ikt_ros.bench.edn`: EDN training time vs epochs (CPU, and a GPU when there is one);
- :mod:`~ikt_ros.bench.sweep`: parallel speedup of the evaluation sweep;
- :mod:`~ikt_ros.bench.memory`: peak RSS of streaming extraction, 1 minute vs 1 hour;
- :mod:`~ikt_ros.bench.protocol`: wall time of the full property protocol on a dataset;
- :mod:`~ikt_ros.bench.references`: the naive reference implementations (bench only);
- :mod:`~ikt_ros.bench.runner`: runs them, checks the targets, writes the JSON.

Nothing in the product imports this package.
"""

MEASUREMENTS: tuple[str, ...] = ("latency", "replay", "kema", "edn", "sweep", "memory",
                                 "protocol")
"""Measurement names in run order (``protocol`` runs only with a dataset)."""
