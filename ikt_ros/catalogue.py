"""The object catalogue of the paper and the recognition tasks defined on it.

95 cylindrical containers named ``color-content-weight``: 5 colors x (6 contents x 3 weights +
``empty-22g``). A task maps an object name to its class label: ``weight`` (4 classes),
``content`` (7 classes) or ``object`` (identity, the name itself).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ikt_ros.errors import ConfigError
from ikt_ros.records import OBJECT_LABEL

COLORS: tuple[str, ...] = ("blue", "green", "red", "white", "yellow")
CONTENTS: tuple[str, ...] = ("buttons", "dices", "marbles", "nutsandbolts", "pasta", "rice")
WEIGHTS: tuple[str, ...] = ("50g", "100g", "150g")
EMPTY_CONTENT = "empty"
EMPTY_WEIGHT = "22g"

TASKS: tuple[str, ...] = ("weight", "content", "object")
PROPERTY_TASKS: tuple[str, ...] = ("weight", "content")


@dataclass(frozen=True)
class ObjectInfo:
    """The parsed name of one catalogue object; ``mass_g`` is the total mass in grams."""

    name: str
    color: str
    content: str
    weight: str

    @property
    def mass_g(self) -> float:
        """Mass in grams, from the weight label (``'150g'`` -> 150.0)."""
        return float(self.weight.rstrip("g"))


def parse_object(name: str) -> ObjectInfo:
    """Parse ``color-content-weight``; raises :class:`ConfigError` for other names."""
    parts = name.split("-")
    if not OBJECT_LABEL.fullmatch(name):
        raise ConfigError(
            f"object name {name!r}: expected 'color-content-weight' such as 'blue-rice-100g'"
        )
    return ObjectInfo(name=name, color=parts[0], content=parts[1], weight=parts[2])


def catalogue() -> tuple[str, ...]:
    """The 95 object names of the paper, sorted (the upstream object index order)."""
    names = [f"{c}-{EMPTY_CONTENT}-{EMPTY_WEIGHT}" for c in COLORS]
    names += [f"{c}-{k}-{w}" for c in COLORS for k in CONTENTS for w in WEIGHTS]
    return tuple(sorted(names))


def task_label(name: str, task: str) -> str:
    """The class label of object ``name`` for ``task`` (``weight``, ``content`` or ``object``)."""
    info = parse_object(name)
    if task == "weight":
        return info.weight
    if task == "content":
        return info.content
    if task == "object":
        return info.name
    raise ConfigError(f"task {task!r}: expected one of {', '.join(TASKS)}")


def task_labels(names: Iterable[str], task: str) -> list[str]:
    """:func:`task_label` for each name."""
    return [task_label(n, task) for n in names]


def check_task(task: str, allowed: Sequence[str] = TASKS) -> str:
    """Return ``task`` if it is one of ``allowed``, else raise :class:`ConfigError`."""
    if task not in allowed:
        raise ConfigError(f"task {task!r}: expected one of {', '.join(allowed)}")
    return task
