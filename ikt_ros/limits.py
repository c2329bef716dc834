"""Documented bounds on every number that sizes an allocation (issue 13, class 4).

A number read from a file (a profile, an ``.npy`` header, a zip entry's size) or given on the
command line is checked against these bounds *before* anything is allocated from it, so a
hostile or careless value is a one-line error, never a ``MemoryError`` or a machine that swaps
for an hour. The bounds are generous for real robots (the README's error model lists them);
change them here, in one place.

Sizes are in bytes unless the name says otherwise.
"""

from __future__ import annotations

import math

from ikt_ros.errors import IktError

MiB = 1 << 20

# --- text configuration files (robot profiles, node parameter files) ---
MAX_CONFIG_BYTES = 1 * MiB
"""Largest profile or parameters file read (ours are about 1 kB)."""
MAX_YAML_DEPTH = 32
"""Deepest nesting of mappings / lists in a YAML file."""
MAX_YAML_NODES = 100_000
"""Most YAML nodes after alias expansion (an alias counts as the whole node it names)."""

# --- feature configuration (a profile's ``features`` section) ---
MAX_JOINTS = 64
MAX_SAMPLE_RATE_HZ = 384_000
MIN_N_FFT, MAX_N_FFT = 16, 65_536
MAX_N_MELS = 512
MAX_TIME_BINS = 1_000
MAX_TOP_DB = 200.0

# --- stream rates and durations ---
MAX_STREAM_RATE_HZ = 384_000.0
"""Highest nominal rate of a stream (profile ``rates_hz``, ``ikt simulate`` rates)."""
MAX_TRIAL_S = 3_600.0
"""Longest trial a profile may allow (``max_trial_s``)."""

# --- counts given on the command line ---
MAX_AUGMENT = 1_000
"""Most augmented copies per trial (``--augment``)."""
MAX_TRIALS = 100_000
"""Most trials per object and behavior (``ikt simulate --trials``)."""

# --- arrays read from files (datasets, bundles) ---
MAX_ARRAY_BYTES = 1_024 * MiB
"""Largest single array a dataset or bundle may declare (its ``.npy`` header, checked before
loading) and the largest decompressed size of one entry of a ``.npz`` archive."""
MAX_JSON_BYTES = 64 * MiB
"""Largest JSON header read (a dataset's index, a bundle's manifest, a folds file)."""
MAX_ARRAY_FILE_BYTES = 1_024 * MiB
"""Largest file of a bundle or dataset that is read (and hashed) at all, and the most bytes all
entries of one ``.npz`` archive may decompress to (ours are a few MB)."""

# --- plausible sensor values (a profile's ``plausible`` section overrides them) ---
MAX_ABS_EFFORT = 1.0e4
"""Largest plausible joint effort magnitude (N m or N): the strongest industrial arms' joints
stay below a few thousand N m. Larger finite values are counted as implausible and dropped."""
MAX_ABS_FORCE = 1.0e5
"""Largest plausible end-effector force component (N)."""

# --- other text inputs ---
MAX_TABLE_BYTES = 64 * MiB
"""Largest trial table or object list read."""

# --- messages ---
MAX_MESSAGE_BYTES = 64 * MiB
"""Largest sensor message taken into a trial; a bigger one is rejected and counted."""


def check_range(name: str, value: float, lo: float, hi: float, *,
                error: type[IktError], where: str = "") -> None:
    """Raise ``error`` naming ``where`` and ``name`` unless ``lo <= value <= hi`` (finite)."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        prefix = f"{where}: " if where else ""
        raise error(f"{prefix}{name}: {value!r} is outside the supported range [{lo:g}, {hi:g}]")
