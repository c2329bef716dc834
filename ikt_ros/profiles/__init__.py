"""Robot profiles from bags: ``ikt profile init`` and ``ikt profile check``.

::

    from ikt_ros.profiles import init_profile, check_profile
    written = init_profile(["run1.bag"], "gizmo.yaml", name="gizmo")   # -> InitResult
    written.profile.joints            # loaded back with ikt_ros.config.load_profile
    result = check_profile("gizmo.yaml", ["run1.bag"])                 # -> CheckResult
    result.ok, result.problems, result.notes

- :mod:`~ikt_ros.profiles.survey`: what the bags hold (topics, types, rates, joints, efforts,
  AudioInfo);
- :mod:`~ikt_ros.profiles.guess`: the choices of a new profile, each with its reason;
- :mod:`~ikt_ros.profiles.write`: the commented YAML text;
- :mod:`~ikt_ros.profiles.check`: a profile against bags (the schema is the loader's job).
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ikt_ros.config import RobotProfile, load_profile
from ikt_ros.errors import ConfigError, IktError
from ikt_ros.io.bags import PathLike
from ikt_ros.profiles.check import CheckResult, check_against, check_profile
from ikt_ros.profiles.guess import ProfileGuess, guess_profile
from ikt_ros.profiles.survey import BagSurvey, survey_bags
from ikt_ros.profiles.write import profile_text

__all__ = ["CheckResult", "InitResult", "check_profile", "default_name", "init_profile"]


@dataclass(frozen=True)
class InitResult:
    """A written profile: its path, the loaded profile, the choices and the bag check."""

    path: Path
    profile: RobotProfile
    guess: ProfileGuess
    check: CheckResult
    survey: BagSurvey


def default_name(bag: PathLike) -> str:
    """A robot name from a bag's name: lower case, ``[a-z0-9_]`` only."""
    stem = Path(bag).name
    for suffix in (".bag", ".mcap", ".db3"):
        stem = stem.removesuffix(suffix)
    name = re.sub(r"[^a-z0-9_]+", "_", stem.lower()).strip("_")
    return name or "my_robot"


def init_profile(bags: Sequence[PathLike], output: PathLike, *, name: str | None = None,
                 overwrite: bool = False, recover: bool = False) -> InitResult:
    """Survey ``bags``, write the profile to ``output`` and load it back.

    The text is written to a temporary file next to ``output`` and loaded with
    :func:`ikt_ros.config.load_profile` before it replaces ``output``, so a profile that the
    loader refuses is never left behind. The loaded profile is then checked against ``bags``.

    :raises ConfigError: ``output`` exists (without ``overwrite``), no bag, a bad name.
    :raises BagError: a bag cannot be read.
    :raises IktError: the written profile does not load (a bug: the message says why).
    """
    if not bags:
        raise ConfigError("profile init: give at least one bag")
    out = Path(output)
    if out.exists() and not overwrite:
        raise ConfigError(f"-o {out}: exists already; not overwriting (use --overwrite)")
    if name is not None and not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
        raise ConfigError(f"--name {name!r}: expected a letter then letters, digits or _")
    survey = survey_bags(bags, recover=recover)
    guess = guess_profile(survey, name or default_name(bags[0]))
    text = profile_text(guess, survey, named=name is not None)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".yaml", dir=out.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        try:
            profile = load_profile(tmp)
        except ConfigError as err:
            raise IktError(f"the profile written for {', '.join(map(str, bags))} does not "
                           f"load ({err}); this is a bug in 'ikt profile init'") from err
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    profile = load_profile(str(out))
    check = check_against(profile, survey, name=str(out))
    return InitResult(path=out, profile=profile, guess=guess, check=check, survey=survey)
