"""KEMA fit time vs number of samples, exact and Nystroem, accuracy, and the dense reference.

Problem: :func:`ikt_ros.bench.data.two_domain_problem` with ``n`` training rows in all (half per
robot, 70 and 60 features, 7 classes, every row labeled) and 1000 held-out target rows. The fit
is :meth:`ikt_ros.projection.kema.KEMA.fit` with the ``scaled`` preset's settings (10
components) and, for ``approximation="nystroem"``, its default 1000 landmarks per domain (so
below 2000 rows the approximation *is* the exact method). Single-threaded.

Accuracy = an RBF SVM (scikit-learn ``SVC()``) trained on the latent rows of both robots and
scored on the held-out target rows projected with the target's projection, in percent, at every
``n`` both were run at; the reported drop is exact minus approximate at the largest of them.

Reference: :func:`ikt_ros.bench.references.dense_kema_eig` (dense ``n x n`` matrices and
``scipy.linalg.eig``) at the sizes in ``REFERENCE_SIZES``; the ratio is its time over the exact
fit's at the largest of them.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from ikt_ros.bench.common import median_time, one_core, ratio
from ikt_ros.bench.data import TwoDomainProblem, two_domain_problem

EXACT_SIZES = {True: (500, 1000, 1900, 3000), False: (500, 1000, 1900, 5000, 8000)}
APPROX_SIZES = {True: (1900, 3000, 20000), False: (500, 1000, 1900, 5000, 8000, 10000,
                                                       20000)}
REFERENCE_SIZES = {True: (500,), False: (500, 1000, 1900)}
"""Sample counts per mode (``quick`` -> sizes); n = rows of both robots together. The reference
sizes are a subset of the exact ones."""

PARAMS: dict[str, Any] = {"mu": 0.5, "n_neighbors": 10, "sigma_scale": 15.0,
                          "max_components": 10}


def _fit(problem: TwoDomainProblem, approximation: str) -> Any:
    from ikt_ros.projection.kema import KEMA

    return KEMA(approximation=approximation, **PARAMS).fit(list(problem.X), list(problem.y))


def latent_accuracy(model: Any, problem: TwoDomainProblem) -> float:
    """Percent of held-out target rows an SVM on both robots' latent rows gets right."""
    from sklearn.svm import SVC

    Z = np.vstack(model.train_embedding_)
    y = np.concatenate(problem.y)
    clf = SVC().fit(Z, y)
    return round(100.0 * float(clf.score(model.transform(problem.X_test, 1), problem.y_test)), 2)


def measure(quick: bool, seed: int = 0) -> dict[str, Any]:
    """Fit times, accuracies and the reference ratio; see the module docstring."""
    from ikt_ros.bench.references import dense_kema_eig

    exact_sizes, approx_sizes = EXACT_SIZES[quick], APPROX_SIZES[quick]
    shared = max(set(exact_sizes) & set(approx_sizes))
    repeats = 1 if quick else 3
    fits: dict[str, dict[str, float]] = {"exact": {}, "nystroem": {}}
    accuracy: dict[str, dict[str, float]] = {"exact": {}, "nystroem": {}}
    ranks: dict[str, int] = {}
    reference: dict[str, Any] = {}
    with one_core():
        _fit(two_domain_problem(200, seed=seed), "exact")  # warm-up (imports, first calls)
        for n in sorted(set(exact_sizes) | set(approx_sizes)):
            problem = two_domain_problem(n, seed=seed)
            for approximation, sizes in (("exact", exact_sizes), ("nystroem", approx_sizes)):
                if n not in sizes:
                    continue
                reps = repeats if n <= 5000 else 1
                seconds, model = median_time(partial(_fit, problem, approximation), reps)
                fits[approximation][str(n)] = round(seconds, 3)
                if n in exact_sizes and n in approx_sizes:
                    accuracy[approximation][str(n)] = latent_accuracy(model, problem)
            if n in REFERENCE_SIZES[quick]:
                seconds, dense = median_time(
                    partial(dense_kema_eig, list(problem.X), list(problem.y), **PARAMS), 1)
                reference[str(n)] = {"dense_eig_s": round(seconds, 3),
                                     "finite_eigenvalues": dense.n_finite,
                                     "of": n}
            if n == 1900:
                ranks = _kernel_ranks(problem)
    ref_n = str(max(REFERENCE_SIZES[quick]))
    speedup = ratio(reference[ref_n]["dense_eig_s"], fits["exact"][ref_n])
    return {
        "kema_fit_s_n1900": fits["exact"]["1900"],
        "kema_fit_s_n20000_approx": fits["nystroem"]["20000"],
        "kema_approx_accuracy_drop_points": round(
            accuracy["exact"][str(shared)] - accuracy["nystroem"][str(shared)], 2),
        "kema_speedup_vs_dense_eig": speedup,
        "details": {
            "fit_s": fits,
            "largest_shared_n": shared,
            "accuracy_percent": accuracy,
            "kernel_rank_per_domain_at_n1900": ranks,
            "dense_reference": reference,
            "reference_n": int(ref_n),
            "n_landmarks": 1000,
            "params": PARAMS,
            "threads": 1,
            "repeats": repeats,
        },
    }


def _kernel_ranks(problem: TwoDomainProblem) -> dict[str, int]:
    from ikt_ros.projection.graphs import distance_graph, rbf_kernel
    from ikt_ros.projection.pencil import truncated_eigh

    out = {}
    for d, X in enumerate(problem.X):
        mean_distance, _ = distance_graph(X, 10)
        lam, _ = truncated_eigh(rbf_kernel(X, X, PARAMS["sigma_scale"] * mean_distance), 1e-8)
        out[str(d)] = int(lam.size)
    return out
