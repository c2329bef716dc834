"""Connect the evaluation sweep's joblib backend to where it runs (a Dask cluster, or locally).

:func:`ikt_ros.evaluation.runner.run_units` hands every (method, fold, count) unit to joblib
with the backend named by ``ikt evaluate --backend``. ``loky``, ``threading`` and
``sequential`` need nothing more. ``dask`` needs a ``distributed.Client``; :func:`backend_session`
opens one for the duration of a command:

- ``--scheduler tcp://HOST:8786`` (or ``IKT_DASK_SCHEDULER``): connect to that running scheduler;
- neither, but ``DASK_SCHEDULER_ADDRESS`` set: Dask's own configuration connects there;
- nothing set: a ``LocalCluster`` on this machine (mainly for trying it out).

Install the optional extra first (``pip install 'ikt_ros[dask]'``) on this machine and on every
worker, which must be able to import ``ikt_ros``.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from ikt_ros.errors import ConfigError

SCHEDULER_ENV = "IKT_DASK_SCHEDULER"
"""Environment variable read when ``--scheduler`` is not given."""


@contextmanager
def backend_session(backend: str, scheduler: str | None = None) -> Iterator[Any]:
    """Yield the ``distributed.Client`` of a ``dask`` backend (closed afterwards), else None.

    :raises ConfigError: a scheduler given for a non-dask backend, or ``dask`` without the
        ``distributed`` package.
    """
    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if backend != "dask":
        if scheduler:
            raise ConfigError(f"--scheduler is for --backend dask, not {backend!r}")
        yield None
        return
    try:  # through importlib: typed the same whether or not the extra is installed
        distributed: Any = importlib.import_module("distributed")
    except ImportError as err:
        raise ConfigError("--backend dask needs the optional extra: pip install "
                          "'ikt_ros[dask]' (dask[distributed])") from err
    try:
        client = distributed.Client(address) if address else distributed.Client()
    except OSError as err:
        raise ConfigError(f"cannot reach the Dask scheduler {address!r}: {err}") from err
    try:
        yield client
    finally:
        client.close()
