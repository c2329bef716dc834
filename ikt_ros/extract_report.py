"""What an extraction did: counts of all it extracted, skipped or failed on, with first causes.

:class:`ExtractionSummary` is filled in by :func:`ikt_ros.extract.extract_bags` and printed by
``ikt extract``; nothing the pipeline drops is left out of it:

- ``trials`` / ``rows``: trials that gave at least one feature row, per behavior; rows per context;
- ``skipped``: trials that gave no row, per reason (``unlabeled``, ``no sensor data``,
  ``no features``, ``duplicate``), each with its first example;
- ``segmentation``: trials the segmenter discarded (``aborted``, ``unfinished``, ...) and stray
  events, per :class:`~ikt_ros.segmentation.OutcomeKind` value, with the first reason;
- ``samples``: samples the segmenter dropped (``late_samples.<modality>``,
  ``bad_samples.<modality>``, ``duplicate_samples.<modality>``: repeated stamps) and, for
  information, ``outside_samples.<modality>`` (samples
  between trials) and ``gap_trials.<modality>`` (trials with a gap);
- ``modalities``: modalities without samples in trials that did give rows (``audio: no samples
  in trial``); ``unrecorded``, for information: modalities whose topic the bag does not have
  (a force-only bag gives force rows only, by design);
- ``feature_errors``: per modality, trials whose present data could not be turned into features;
- ``failed_messages``: per topic, messages that could not be deserialised or converted;
- ``flat_lined``: per modality, kept trials whose sensor was constant (flat-lined or dead;
  its features are kept, so this is a warning, not a problem);
- ``data_loss``: with ``recover=True``, every damaged place of a bag and the messages it cost
  (``lost_messages`` in all); the dataset then holds what the intact part gave;
- ``notes``: everything else worth knowing (assumed audio format, events ignored because a trial
  table was given, topics absent from a bag, joint-name mismatches).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

__all__ = ["BagResult", "ExtractionSummary", "Tally"]

PROBLEM_SAMPLES = ("late_samples", "bad_samples", "duplicate_samples")
"""Sample counters of the segmentation report that mean data was lost."""


@dataclass
class Tally:
    """Counts per key, each with the first message given for that key."""

    counts: Counter[str] = field(default_factory=Counter)
    first: dict[str, str] = field(default_factory=dict)

    def add(self, key: str, message: str = "", n: int = 1) -> None:
        """Count ``n`` more of ``key``; the first non-empty ``message`` per key is kept."""
        self.counts[key] += n
        if message and key not in self.first:
            self.first[key] = message

    def total(self) -> int:
        """Sum of all counts."""
        return sum(self.counts.values())

    def __bool__(self) -> bool:
        return self.total() > 0

    def describe(self) -> list[str]:
        """One line per key, largest count first: ``"key: n (first: message)"``."""
        lines = []
        for key, n in sorted(self.counts.items(), key=lambda kv: (-kv[1], kv[0])):
            first = self.first.get(key)
            lines.append(f"{key}: {n}" + (f" (first: {first})" if first else ""))
        return lines

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """``{key: {"count": n, "first": message}}``, JSON-ready."""
        return {k: {"count": n, "first": self.first.get(k, "")}
                for k, n in sorted(self.counts.items())}


@dataclass
class BagResult:
    """One bag of an extraction: its format, the topic read per stream, messages and trials."""

    path: str
    format: str
    topics: dict[str, str]
    messages: int = 0
    trials: int = 0
    seconds: float = 0.0


@dataclass
class ExtractionSummary:
    """Everything an extraction extracted, skipped and failed on (see the module docstring)."""

    robot: str
    bags: list[BagResult] = field(default_factory=list)
    trials: Counter[str] = field(default_factory=Counter)
    rows: Counter[str] = field(default_factory=Counter)
    skipped: Tally = field(default_factory=Tally)
    segmentation: Tally = field(default_factory=Tally)
    samples: Counter[str] = field(default_factory=Counter)
    modalities: Tally = field(default_factory=Tally)
    unrecorded: Counter[str] = field(default_factory=Counter)
    feature_errors: Tally = field(default_factory=Tally)
    failed_messages: Tally = field(default_factory=Tally)
    flat_lined: Tally = field(default_factory=Tally)
    data_loss: list[str] = field(default_factory=list)
    lost_messages: int = 0
    notes: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def extracted(self) -> int:
        """Trials that gave at least one feature row."""
        return sum(self.trials.values())

    @property
    def messages(self) -> int:
        """Messages read, all bags."""
        return sum(b.messages for b in self.bags)

    def lost_samples(self) -> Counter[str]:
        """The ``late_samples`` / ``bad_samples`` / ``duplicate_samples`` counters (data the
        segmenter dropped)."""
        return Counter({k: n for k, n in self.samples.items()
                        if k.split(".", 1)[0] in PROBLEM_SAMPLES})

    @property
    def problems(self) -> bool:
        """True when anything was skipped, discarded, dropped or failed (notes do not count)."""
        return bool(self.skipped or self.segmentation or self.modalities or self.feature_errors
                    or self.failed_messages or self.lost_samples() or self.data_loss)

    def note(self, text: str) -> None:
        """Add a note (each distinct text once)."""
        if text not in self.notes:
            self.notes.append(text)

    def lines(self) -> list[str]:
        """The human-readable summary ``ikt extract`` prints."""
        n_bags = len(self.bags)
        out = [
            f"{self.robot}: {self.extracted} trials extracted from {n_bags} "
            f"bag{'s' if n_bags != 1 else ''} ({self.messages} messages, "
            f"{self.elapsed_s:.1f} s), {len(self.rows)} contexts, {sum(self.rows.values())} rows"
        ]
        if self.trials:
            out.append("  trials per behavior: " + ", ".join(
                f"{b} {n}" for b, n in sorted(self.trials.items())))
        sections = [
            ("trials skipped", self.skipped),
            ("trials discarded or events ignored by segmentation", self.segmentation),
            ("modalities without samples (the trial's other modalities were kept)",
             self.modalities),
            ("feature errors (trial kept for its other modalities)", self.feature_errors),
            ("messages that failed to convert", self.failed_messages),
            ("trials with a flat-lined (constant) sensor, features kept", self.flat_lined),
        ]
        for title, tally in sections:
            if tally:
                out.append(f"warning: {title}: {tally.total()}")
                out.extend(f"  {line}" for line in tally.describe())
        if self.data_loss:
            out.append(f"warning: data lost in damaged bags: about {self.lost_messages} messages "
                       f"in {len(self.data_loss)} damaged place(s); the rest was extracted")
            out.extend(f"  {line}" for line in self.data_loss)
        lost = self.lost_samples()
        if lost:
            out.append(f"warning: samples dropped by segmentation: {sum(lost.values())}")
            out.extend(f"  {k}: {n}" for k, n in sorted(lost.items()))
        info = {k: n for k, n in self.samples.items() if k not in lost}
        if info:
            out.append("info: " + ", ".join(f"{k} {n}" for k, n in sorted(info.items())))
        if self.unrecorded:
            out.append("info: trials without a modality the bag does not record: " + ", ".join(
                f"{m} {n}" for m, n in sorted(self.unrecorded.items())))
        out.extend(f"note: {text}" for text in self.notes)
        if not self.problems:
            out.append("nothing skipped, nothing failed")
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form of the whole summary (``ikt extract --json``)."""
        return {
            "robot": self.robot,
            "extracted": self.extracted,
            "messages": self.messages,
            "elapsed_s": round(self.elapsed_s, 3),
            "bags": [vars(b) for b in self.bags],
            "trials_per_behavior": dict(sorted(self.trials.items())),
            "rows_per_context": dict(sorted(self.rows.items())),
            "skipped": self.skipped.to_dict(),
            "segmentation": self.segmentation.to_dict(),
            "samples": dict(sorted(self.samples.items())),
            "modalities": self.modalities.to_dict(),
            "unrecorded": dict(sorted(self.unrecorded.items())),
            "feature_errors": self.feature_errors.to_dict(),
            "failed_messages": self.failed_messages.to_dict(),
            "flat_lined": self.flat_lined.to_dict(),
            "data_loss": list(self.data_loss),
            "lost_messages": self.lost_messages,
            "notes": list(self.notes),
            "problems": self.problems,
        }
