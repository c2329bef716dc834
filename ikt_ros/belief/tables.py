"""Episodes as arrays: per-context log-probabilities of (object, trial) episodes of one task.

An *episode* is one exploration of an object: trial ``t`` of every behavior on object ``o``
(the property protocol scores the same rows with all 21 contexts combined). The training side
builds a table from the recognisers' out-of-fold probabilities (:func:`table_from_oof`, never
test objects); the anytime protocol builds one from a fold's test rows (:func:`table_from_rows`).
Fitting, plan learning and evaluation all read these tables.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ikt_ros.belief.fusion import EPS
from ikt_ros.errors import ModelError
from ikt_ros.records import BEHAVIORS, Context, F64Array


@dataclass(frozen=True)
class EpisodeTable:
    """``n`` episodes of one task.

    ``classes``: the task's labels; ``y`` ``(n,)``: index of the true class (``-1``: a label
    outside ``classes``); ``objects``, ``trials`` ``(n,)``: the episode keys; ``log_p[key]``
    ``(n, n_classes)``: ``log(eps + p)`` of that context's calibrated distribution;
    ``weight`` ``(n,)``: how much each episode counts in a fit (``None``: 1 each; a pooled
    table of the target's and the source's episodes, :func:`pooled`, weighs them apart).
    """

    classes: tuple[str, ...]
    y: npt.NDArray[np.intp]
    objects: npt.NDArray[np.str_]
    trials: npt.NDArray[np.int64]
    log_p: Mapping[str, F64Array]
    weight: F64Array | None = None

    def __len__(self) -> int:
        return int(self.y.shape[0])

    def weights(self) -> F64Array:
        """``(n,)`` episode weights (ones when the table carries none)."""
        return np.ones(len(self)) if self.weight is None else self.weight

    @property
    def behaviors(self) -> list[str]:
        """Behaviors with at least one context, in the paper's order (others after, sorted)."""
        present = {Context.parse(k).behavior for k in self.log_p}
        return [b for b in BEHAVIORS if b in present] + sorted(present - set(BEHAVIORS))

    def contexts_of(self, behaviors: Sequence[str]) -> list[str]:
        """Context keys of the given behaviors."""
        wanted = set(behaviors)
        return [k for k in self.log_p if Context.parse(k).behavior in wanted]

    def subset(self, rows: npt.NDArray[np.intp] | npt.NDArray[np.bool_]) -> EpisodeTable:
        """The table restricted to ``rows``."""
        return EpisodeTable(self.classes, self.y[rows], self.objects[rows], self.trials[rows],
                            {k: v[rows] for k, v in self.log_p.items()},
                            None if self.weight is None else self.weight[rows])

    def rename(self, mapping: Mapping[str, str]) -> EpisodeTable:
        """Context keys renamed (``mapping[old] = new``; keys not in it are dropped)."""
        return EpisodeTable(self.classes, self.y, self.objects, self.trials,
                            {mapping[k]: v for k, v in self.log_p.items() if k in mapping},
                            self.weight)


def pooled(own: EpisodeTable, other: EpisodeTable, mass: float) -> EpisodeTable:
    """``own``'s episodes (weight 1 each) and ``other``'s, together weighing ``mass`` times
    ``own``'s total (``other`` re-weighted; ``mass`` 0: ``own`` alone).

    Both tables must have the same classes (:func:`ikt_ros.belief.learn.align`); only the
    contexts both carry are kept.
    """
    if own.classes != other.classes:
        raise ModelError(f"pooled episodes: classes differ ({own.classes} vs {other.classes})")
    if mass <= 0 or not len(other):
        return own
    keys = [k for k in own.log_p if k in other.log_p]
    w_own = own.weights()
    w_other = other.weights() * (mass * float(w_own.sum()) / float(other.weights().sum()))
    return EpisodeTable(
        own.classes, np.concatenate([own.y, other.y]),
        np.concatenate([own.objects, other.objects]).astype(np.str_),
        np.concatenate([own.trials, other.trials]),
        {k: np.concatenate([own.log_p[k], other.log_p[k]]) for k in keys},
        np.concatenate([w_own, w_other]))


def table_from_rows(classes: Sequence[str], labels: Sequence[str] | npt.NDArray[np.str_],
                    objects: Sequence[str] | npt.NDArray[np.str_],
                    trials: Sequence[int] | npt.NDArray[np.int64],
                    proba: Mapping[str, F64Array]) -> EpisodeTable:
    """A table from rows that line up across contexts (``proba[key]`` ``(n, n_classes)``)."""
    cls = tuple(classes)
    index = {c: i for i, c in enumerate(cls)}
    y = np.asarray([index.get(str(v), -1) for v in labels], dtype=np.intp)
    n = len(y)
    for key, p in proba.items():
        if p.shape != (n, len(cls)):
            raise ModelError(f"episode table {key}: expected ({n}, {len(cls)}), got {p.shape}")
    return EpisodeTable(cls, y, np.asarray(objects, dtype=np.str_),
                        np.asarray(trials, dtype=np.int64),
                        {k: np.log(EPS + np.asarray(p, dtype=np.float64))
                         for k, p in proba.items()})


def table_from_oof(recognizer: object, *, min_episodes: int = 4) -> EpisodeTable | None:
    """The target's training episodes as the recogniser saw them out of fold.

    ``recognizer`` is a fitted :class:`ikt_ros.recognition.CombinedRecognizer`. Only rows that
    are real target trials (``trials >= 0``) and whose class was in their fold's training rows
    count; an episode needs every such context. ``None`` when fewer than ``min_episodes``
    remain (too few objects for an out-of-fold estimate).
    """
    oof = getattr(recognizer, "oof_", {})
    classes = tuple(getattr(recognizer, "classes_", ()))
    keyed: dict[str, dict[tuple[str, int], int]] = {}
    for key, o in oof.items():
        rows = np.flatnonzero((o.trials >= 0) & o.valid)
        if len(rows):
            keyed[key] = {(str(o.groups[r]), int(o.trials[r])): int(r) for r in rows}
    if not keyed:
        return None
    common = set.intersection(*(set(v) for v in keyed.values()))
    episodes = sorted(common)
    if len(episodes) < min_episodes:
        return None
    first = oof[next(iter(keyed))]
    rows0 = [keyed[next(iter(keyed))][e] for e in episodes]
    labels = first.y[rows0]
    proba = {k: oof[k].proba[[keyed[k][e] for e in episodes]] for k in keyed}
    return table_from_rows(classes, labels, [e[0] for e in episodes],
                           [e[1] for e in episodes], proba)
