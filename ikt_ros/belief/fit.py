"""Fit the belief's fusion weights on out-of-fold episodes (never on test objects).

The weights ``w >= 0`` of :class:`~ikt_ros.belief.fusion.TaskFusion` maximise the fused
log-likelihood of the training episodes, averaged over the behavior subsets a robot may have
done (every single behavior, every behavior, and seeded random subsets), minus an L1 penalty::

    minimise  mean_S mean_e [ logsumexp_c z_eS(c) - z_eS(y_e) ] + l1 * sum_k w_k,
    z_eS(c) = sum_{k in S} w_k log(eps + p_ek(c))

The problem is convex in ``w`` (log-sum-exp of a linear map minus a linear term); L-BFGS-B
with bounds ``w >= 0`` solves it. On ``w >= 0`` the L1 term is linear, so it is smooth there and
sets contexts that do not add likelihood to exactly 0 (pruning). Averaging over subsets makes
the same weights calibrated after one behavior and after all of them; the overall scale
absorbs the temperature (``T = 1``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from ikt_ros.belief.fusion import TaskFusion, softmax_rows
from ikt_ros.belief.tables import EpisodeTable
from ikt_ros.records import F64Array

L1 = 0.002
"""L1 penalty per unit of weight (nats per episode); pruning strength."""

TEMPERATURE_PRIOR = 5.0
"""Episodes' worth of a standard normal prior on ``log T`` (centred on ``T = 1``, the scale the
weights were fitted at). On a handful of episodes that the fused belief gets all right, the
likelihood alone drives ``T`` to its lower bound (an overconfident belief); with hundreds the
prior is negligible."""


def behavior_subsets(behaviors: Sequence[str], *, n_random: int = 14,
                     seed: int = 0) -> list[tuple[str, ...]]:
    """Every single behavior, all of them, and ``n_random`` seeded subsets of 2..B-1."""
    subsets = [(b,) for b in behaviors] + [tuple(behaviors)]
    rng = np.random.default_rng(seed)
    n = len(behaviors)
    if n > 2:
        for _ in range(n_random):
            size = int(rng.integers(2, n))
            pick = sorted(rng.choice(n, size=size, replace=False).tolist())
            subsets.append(tuple(behaviors[i] for i in pick))
    return subsets


def _stack(table: EpisodeTable, keys: Sequence[str]) -> F64Array:
    return np.stack([table.log_p[k] for k in keys], axis=1)  # (n, K, C)


def _masks(table: EpisodeTable, keys: Sequence[str],
           subsets: Sequence[Sequence[str]]) -> F64Array:
    from ikt_ros.records import Context

    behavior = [Context.parse(k).behavior for k in keys]
    return np.asarray([[1.0 if b in set(s) else 0.0 for b in behavior] for s in subsets])


def fused_nll(table: EpisodeTable, fusion: TaskFusion, keys: Sequence[str]) -> float:
    """Mean negative log-likelihood of the true classes, fusing the contexts ``keys``."""
    valid = table.y >= 0
    if not np.any(valid):
        return float("nan")
    z = fusion.pooled_log_scores({k: table.log_p[k][valid] for k in keys})
    p = softmax_rows(z)
    return float(-np.mean(np.log(np.clip(p[np.arange(len(p)), table.y[valid]], 1e-12, None))))


def fit_weights(table: EpisodeTable, *, l1: float = L1, seed: int = 0,
                subsets: Sequence[Sequence[str]] | None = None) -> dict[str, float]:
    """Context weights maximising the subset-averaged fused log-likelihood (module docstring)."""
    valid = table.y >= 0
    keys = sorted(table.log_p)
    if not keys or not np.any(valid):
        return dict.fromkeys(keys, 0.0)
    L = _stack(table.subset(valid), keys)
    y = table.y[valid]
    ew = table.weights()[valid]
    ew = ew / ew.sum()  # episode weights, summing to 1 (the weighted mean)
    subs = list(subsets) if subsets is not None else behavior_subsets(table.behaviors, seed=seed)
    M = _masks(table, keys, subs)  # (S, K)
    n = L.shape[0]
    Ly = L[np.arange(n), :, y]  # (n, K): log p_k(true class)

    def objective(w: F64Array) -> tuple[float, F64Array]:
        total, grad = 0.0, np.zeros_like(w)
        for m in M:
            wm = w * m
            z = np.einsum("nkc,k->nc", L, wm)
            zmax = z.max(axis=1, keepdims=True)
            e = np.exp(z - zmax)
            s = e.sum(axis=1, keepdims=True)
            p = e / s
            total += float(ew @ (np.log(s[:, 0]) + zmax[:, 0] - z[np.arange(n), y]))
            expected = np.einsum("nc,nkc->nk", p, L)  # E_p[log p_k]
            grad += m * (ew @ (expected - Ly))
        k = len(M)
        return total / k + l1 * float(w.sum()), grad / k + l1

    w0 = np.full(len(keys), 1.0 / len(keys))
    result = minimize(objective, w0, jac=True, method="L-BFGS-B",
                      bounds=[(0.0, None)] * len(keys))
    w = np.where(result.x < 1e-4, 0.0, result.x)
    return {k: float(v) for k, v in zip(keys, w, strict=True)}


def fit_temperatures(table: EpisodeTable, weights: dict[str, float], *, max_subsets: int = 21,
                     seed: int = 0, prior: float | None = None) -> tuple[float, ...]:
    """Temperature ``T_m`` after ``m`` = 1..B behaviors: minimises the NLL of the fused
    posterior over (up to ``max_subsets`` seeded) subsets of ``m`` behaviors, plus a weak
    prior on ``log T`` worth ``prior`` episodes (default :data:`TEMPERATURE_PRIOR`)."""
    import itertools

    valid = table.y >= 0
    behaviors = table.behaviors
    keys = [k for k in sorted(weights) if k in table.log_p and weights[k] > 0]
    if not keys or not np.any(valid):
        return ()
    L = _stack(table.subset(valid), keys)
    y = table.y[valid]
    ew = table.weights()[valid]
    # per episode, like the NLL
    prior = 0.5 * (TEMPERATURE_PRIOR if prior is None else prior) / float(ew.sum())
    rng = np.random.default_rng(seed)
    w = np.asarray([weights[k] for k in keys])
    out = []
    for m in range(1, len(behaviors) + 1):
        combos = list(itertools.combinations(behaviors, m))
        if len(combos) > max_subsets:
            combos = [combos[i] for i in sorted(rng.choice(len(combos), max_subsets,
                                                           replace=False))]
        M = _masks(table, keys, combos)
        zs = [np.einsum("nkc,k->nc", L, w * mask) for mask in M if mask.any()]
        if not zs:
            out.append(1.0)
            continue

        def nll(log_t: float, zs: list[F64Array] = zs) -> float:
            total = 0.0
            for z in zs:
                p = softmax_rows(z / np.exp(log_t))
                total += float(-np.average(np.log(np.clip(p[np.arange(len(y)), y], 1e-12,
                                                          None)), weights=ew))
            return total / len(zs) + prior * log_t ** 2

        res = minimize_scalar(nll, bounds=(np.log(0.05), np.log(20.0)), method="bounded")
        out.append(round(float(np.exp(res.x)), 6))
    return tuple(out)


def fit_repeat_gain(table: EpisodeTable, fusion: TaskFusion, *, n_orders: int = 12,
                    max_trials: int = 2, seed: int = 0) -> float:
    """``repeat_gain`` of :meth:`TaskFusion.temperature_after` (temperatures fixed) that
    minimises the NLL of beliefs with repeats: prefixes of ``n_orders`` seeded random orders
    of every behavior ``max_trials`` times (a repeat: the object's next recorded trial).
    0 where no object has several trials."""
    from dataclasses import replace

    from ikt_ros.belief.order import has_repeats, prefix_posteriors

    valid = table.y >= 0
    sub = table.subset(valid)
    if not len(sub) or not has_repeats(sub) or max_trials < 2:
        return 0.0
    behaviors = [b for b in sub.behaviors
                 if any(fusion.context_weights.get(k, 0.0) > 0 for k in sub.contexts_of([b]))]
    if not behaviors:
        return 0.0
    rng = np.random.default_rng(seed)
    orders = [[behaviors[i] for i in rng.permutation(np.repeat(np.arange(len(behaviors)),
                                                                max_trials))]
              for _ in range(n_orders)]
    y, ew = sub.y, sub.weights()

    def nll(gain: float) -> float:
        f = replace(fusion, repeat_gain=float(gain))
        total, count = 0.0, 0
        for order in orders:
            post = prefix_posteriors(sub, f, order)
            seen: set[str] = set()
            for k, b in enumerate(order):
                if b in seen:  # only beliefs that include a repeat
                    p = post[k][np.arange(len(y)), y]
                    total += float(-np.average(np.log(np.clip(p, 1e-12, None)), weights=ew))
                    count += 1
                seen.add(b)
        return total / max(count, 1)

    res = minimize_scalar(nll, bounds=(0.0, 3.0), method="bounded",
                          options={"xatol": 1e-2})
    return round(float(res.x), 4)
