"""Typical robot seconds per behavior, for the plan's time cost and the anytime protocol.

Feature datasets keep one vector per (object, trial, context) and no trial stamps (neither our
extractor's nor the published UR5 features), so the durations come from the simulator's
nominal trial lengths (:data:`ikt_ros.sim.behaviors.NOMINAL_DURATION_S`, the lengths its bags
are recorded with); ``durations_from`` says so in every bundle and report.
"""

from __future__ import annotations

from collections.abc import Sequence

from ikt_ros.records import BEHAVIORS

DURATIONS_FROM = "simulator nominal trial lengths (datasets store no trial stamps)"


def behavior_durations(behaviors: Sequence[str] = BEHAVIORS) -> dict[str, float]:
    """Seconds per behavior; a behavior the simulator does not know gets their median."""
    from ikt_ros.sim.behaviors import NOMINAL_DURATION_S

    known = sorted(NOMINAL_DURATION_S.values())
    median = known[len(known) // 2]
    return {b: float(NOMINAL_DURATION_S.get(b, median)) for b in behaviors}
