"""One exception tree for the whole package.

Every error a user can cause (a bad file, a wrong option, a malformed message) is raised as a
subclass of :class:`IktError` with a message that names the file, topic or field and says what was
expected. The command line maps each class to an exit code (see :data:`EXIT_CODES`) and prints the
message without a traceback. Foreign errors are re-raised as ours with ``raise ... from err``.
"""

from __future__ import annotations


class IktError(Exception):
    """Base class of every error ikt_ros raises on purpose."""

    exit_code = 1


class ConfigError(IktError, ValueError):
    """A robot profile, feature configuration, parameter or command-line option is invalid."""

    exit_code = 2


class DatasetError(IktError):
    """A feature dataset store (or the published upstream format) cannot be read or is invalid."""

    exit_code = 3


class UnsafePickleError(DatasetError):
    """A pickle asked for a global outside the importer's allow-list; nothing was executed."""

    exit_code = 4


class BagError(IktError):
    """A bag cannot be opened, read or written."""

    exit_code = 5


class DataLossError(BagError):
    """A bag is damaged (truncated or corrupt): it cannot be read whole.

    Raised when reading without recovery (the message says what is damaged and how to go on);
    with ``recover=True`` the intact part is read and the losses are counted instead, and the
    ``ikt`` commands still exit with this code (a partial result is not a complete one).
    """

    exit_code = 6


class MessageError(IktError, ValueError):
    """A single message is malformed (wrong field shape, unknown encoding, ...)."""

    exit_code = 7


class SegmentationError(IktError):
    """Behavior events or a trial table cannot be turned into trials."""

    exit_code = 8


class FeatureError(IktError, ValueError):
    """Features cannot be computed from a trial (too short, wrong shape, ...)."""

    exit_code = 9


class ModelError(IktError):
    """A projection or recogniser is used wrongly (not fitted, wrong input shape, ...)."""

    exit_code = 10


class BundleError(IktError):
    """A model bundle is missing, tampered, of another format version, or for other features."""

    exit_code = 11


class EvaluationError(IktError):
    """An evaluation protocol cannot run with the given data, folds or options."""

    exit_code = 12


class OutputError(IktError):
    """An output cannot be written: it exists and is not ours to replace, the folder is
    read-only or full, or a file is where a folder is expected (or the reverse)."""

    exit_code = 13


class IncompleteError(IktError):
    """A command ran to its end but lost part of its input on the way (``ikt replay``: fewer
    predictions than trials); what it produced is written, and the message says what was lost."""

    exit_code = 14


EXIT_CODES: dict[str, int] = {
    cls.__name__: cls.exit_code
    for cls in (
        IktError,
        ConfigError,
        DatasetError,
        UnsafePickleError,
        BagError,
        DataLossError,
        MessageError,
        SegmentationError,
        FeatureError,
        ModelError,
        BundleError,
        EvaluationError,
        OutputError,
        IncompleteError,
    )
}
"""Exit code of the ``ikt`` command for each error class (documented in the README)."""


def error_reason(err: BaseException) -> str:
    """An exception's message as one clause for our own messages: stripped, no final full stop,
    the class name when the message is empty (``"file is not a database"``)."""
    return str(err).strip().rstrip(".") or type(err).__name__
