"""The source robot's context statistics, for a target with too few objects of its own.

A baseline recogniser is trained on the source robot's own rows of the source contexts; its
out-of-fold episodes (:func:`ikt_ros.belief.tables.table_from_oof`) say which of the source's
contexts and behaviors are informative and how they confuse the classes. Keys are renamed to
the target contexts they are paired with, so :func:`ikt_ros.belief.learn.fit_belief` can fit
the target's fusion and plan on them.
"""

from __future__ import annotations

from collections.abc import Sequence

from ikt_ros.belief.tables import EpisodeTable, table_from_oof
from ikt_ros.dataset import FeatureDataset
from ikt_ros.records import Context
from ikt_ros.transfer import (
    SourceSide,
    TransferOptions,
    resolve_item,
    source_contexts,
    train_transfer,
)


def source_tables(
    source: FeatureDataset,
    source_robot: str,
    pairs: Sequence[tuple[SourceSide, Context]],
    objects: Sequence[str],
    tasks: Sequence[str],
    *,
    classifier: str = "default",
    seed: int = 0,
) -> dict[str, EpisodeTable]:
    """Per task, the source's out-of-fold episodes keyed by the paired target contexts.

    ``objects``: the source objects that may be used (strict setting: not the target's test
    objects). Tasks whose source table is empty are left out. A target context paired with
    several source contexts borrows the first one's statistics (with several source robots,
    the first robot's).
    """
    # with several source robots (RobotContext items): the first robot's contexts
    items = [(resolve_item(source_contexts(s)[0], source_robot), t) for s, t in pairs]
    robot = items[0][0][0] if items else source_robot
    first = [(c, t) for (r, c), t in items if r == robot]
    own_pairs = sorted({s for s, _ in first}, key=lambda c: c.key)
    rename = {s.key: t.key for s, t in first}
    usable = set(source.objects(robot))
    out = {}
    for task in tasks:
        options = TransferOptions(method="baseline", task=task, classifier=classifier, seed=seed)
        model = train_transfer(options, source, robot, [o for o in objects if o in usable],
                               [(c, c) for c in own_pairs])
        table = table_from_oof(model.recognizer)
        if table is not None:
            out[task] = table.rename(rename)
    return out
