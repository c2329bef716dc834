"""Which classes the target's own objects let training-time evidence test.

Every choice a bundle makes from the target's objects (the gate's weights, the belief's fusion
weights, temperatures and stopping thresholds) is scored out of fold, grouped by object: a
held-out object is judged by recognisers trained on the other objects. A class with fewer than
two target objects can therefore never be tested. Its held-out object's class is missing from
its fold, and what is decided rests on the other classes alone. The weights, though, apply to
novel objects of every class.

When the explored objects are unbalanced this matters. docs/simulator.md, "Noticed in session
12", has the case: a demo target with five 150 g objects, three 50 g, and one each of 22 g and
100 g. The gate measured the target-only recogniser on 150 g and 50 g, found it good and gave
it most of the weight. On the 33 of 85 novel objects that weigh 22 g or 100 g that cost the
gated bundle 30 points against KEMA. This module does not change any decision. It says, in
the bundle's manifest, in ``ikt train``'s output and in the transfer node's log at load, which
classes the evidence could not test, so that a user can explore another object of them or
compare bundles.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ikt_ros.catalogue import task_label

UNTESTED_BELOW = 2
"""Objects a class needs among the target's for out-of-fold evidence to test it."""

SUGGESTED_PER_CLASS = 2
"""Objects named per untested class in a note's candidates."""

IDENTITY_TASKS: tuple[str, ...] = ("object",)
"""Tasks whose every class is one object by definition: nothing to report."""


@dataclass(frozen=True)
class ClassSupport:
    """The target's objects per class of one task (``objects_per_class``, every class of the
    task, 0 for a class none of them has)."""

    task: str
    objects_per_class: Mapping[str, int]

    @property
    def tested(self) -> list[str]:
        """Classes with at least :data:`UNTESTED_BELOW` objects, in class order."""
        return [c for c, n in self.objects_per_class.items() if n >= UNTESTED_BELOW]

    @property
    def single(self) -> list[str]:
        """Classes with exactly one target object."""
        return [c for c, n in self.objects_per_class.items() if n == 1]

    @property
    def absent(self) -> list[str]:
        """Classes no target object has (a target-only recogniser can never name them)."""
        return [c for c, n in self.objects_per_class.items() if n == 0]

    @property
    def untested(self) -> list[str]:
        """Classes out-of-fold evidence cannot test: :attr:`single`, then :attr:`absent`."""
        return [*self.single, *self.absent]

    def to_dict(self) -> dict[str, Any]:
        """JSON form (the manifest's ``class_support[task]``)."""
        return {"objects_per_class": dict(self.objects_per_class), "tested": self.tested,
                "single": self.single, "absent": self.absent}

    @classmethod
    def from_dict(cls, task: str, doc: Mapping[str, Any]) -> ClassSupport:
        """Inverse of :meth:`to_dict`."""
        return cls(task=task, objects_per_class={str(c): int(n) for c, n in
                                                 doc.get("objects_per_class", {}).items()})

    def note(self, candidates: Sequence[str] = ()) -> str | None:
        """One line for a user when some class cannot be tested, else None; ``candidates``:
        objects the target could explore next (e.g. the source's), up to
        :data:`SUGGESTED_PER_CLASS` of each untested class are named."""
        untested = self.untested
        if not untested:
            return None
        held = ", ".join(f"{c} ({self.objects_per_class[c]})" for c in self.tested) or "none"
        parts = []
        if self.single:
            parts.append(f"{', '.join(self.single)} (one target object each)")
        if self.absent:
            parts.append(f"{', '.join(self.absent)} (no target object)")
        text = (f"{self.task}: out-of-fold evidence tests {len(self.tested)} of "
                f"{len(self.objects_per_class)} classes, those with two or more target objects: "
                f"{held}; it cannot test {'; '.join(parts)}. The gate's weights and the belief's "
                "thresholds rest on the tested classes only; explore a second object of the "
                "others to test them (docs/simulator.md, 'Noticed in session 12').")
        by_class: dict[str, list[str]] = {}
        for name in sorted(set(candidates)):
            label = task_label(name, self.task)
            if label in untested and len(by_class.setdefault(label, [])) < SUGGESTED_PER_CLASS:
                by_class[label].append(name)
        if by_class:
            text += " Candidates: " + "; ".join(f"{c}: {', '.join(by_class[c])}"
                                                for c in untested if c in by_class) + "."
        return text

    def short_note(self) -> str | None:
        """The note in one short line (a log line), else None."""
        untested = self.untested
        if not untested:
            return None
        verb, them = ("has", "it") if len(untested) == 1 else ("have", "them")
        return (f"{self.task}: {', '.join(untested)} {verb} fewer than two target objects; the "
                f"gate's weights and the belief's thresholds were not tested on {them} "
                "(manifest class_support)")


def class_support(objects: Sequence[str], task: str,
                  classes: Sequence[str]) -> ClassSupport | None:
    """The support of ``task``'s ``classes`` among the target's ``objects`` (names that carry
    their labels, :func:`~ikt_ros.catalogue.task_label`); None for an identity task."""
    if task in IDENTITY_TASKS:
        return None
    counts = Counter(task_label(str(o), task) for o in objects)
    return ClassSupport(task=task, objects_per_class={str(c): int(counts.get(str(c), 0))
                                                      for c in classes})


def support_notes(manifest: Mapping[str, Any], candidates: Sequence[str] = (), *,
                  short: bool = False) -> list[str]:
    """The notes of a bundle manifest's ``class_support`` (none for bundles written before
    it existed); ``candidates`` as in :meth:`ClassSupport.note`; ``short``: the one-line
    form (:meth:`ClassSupport.short_note`)."""
    stored = manifest.get("class_support")
    if not isinstance(stored, Mapping):
        return []
    notes = []
    for task, doc in stored.items():
        if not isinstance(doc, Mapping):
            continue
        try:
            support = ClassSupport.from_dict(str(task), doc)
            note = support.short_note() if short else support.note(candidates)
        except (AttributeError, TypeError, ValueError):
            continue  # advice only: a malformed entry must not stop a bundle from loading
        if note:
            notes.append(note)
    return notes
