"""Batch studies on a Dask cluster: ``--scheduler ADDRESS`` of ``ctr-fmu estimate-study`` and of the
randomised campaign (docs/estimation.md, "Batch studies").

:func:`scheduler_executor` connects a ``distributed.Client`` to a running scheduler and yields its
``Client.get_executor()``, a :class:`concurrent.futures.Executor`, so the study and the campaign run
unchanged: every sample (case) is a pure function of picklable inputs and its own seed, and the
results equal the local pool's. ``ADDRESS`` is a scheduler address (``tcp://host:8786``,
``host:8786``) or the path of a scheduler file (``dask scheduler --scheduler-file FILE``).

dask's ``distributed`` is an optional dependency: ``pip install "ctr-fmu[cluster]"``. A missing
package, a scheduler that does not answer within ``timeout`` s, or one without any worker raises
:class:`SchedulerUnavailable`, whose message names ``--scheduler``.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

__all__ = ["CONNECT_TIMEOUT", "INSTALL_HINT", "SchedulerUnavailable", "connect", "scheduler_executor"]

CONNECT_TIMEOUT = 20.0  # s: to reach the scheduler, and again for its first worker
INSTALL_HINT = 'pip install "ctr-fmu[cluster]"'


class SchedulerUnavailable(RuntimeError):
    """``--scheduler ADDRESS`` cannot be used: dask's ``distributed`` is not installed, or no
    scheduler (or no worker) answered at ``ADDRESS`` in time."""


def connect(address: str, timeout: float | None = None):
    """A ``distributed.Client`` of the scheduler at ``address`` (or of the scheduler file at that
    path) with at least one worker, waiting at most ``timeout`` s (default :data:`CONNECT_TIMEOUT`)
    for each."""
    timeout = CONNECT_TIMEOUT if timeout is None else float(timeout)
    try:
        from distributed import Client
    except ImportError as exc:
        raise SchedulerUnavailable(f"--scheduler needs dask's distributed package ({exc}): {INSTALL_HINT}") from None
    if not isinstance(address, str) or not address.strip():
        raise SchedulerUnavailable(f"--scheduler {address!r}: give a scheduler address (tcp://host:port) or a scheduler file")
    target = Path(address)
    by_file = "://" not in address and target.is_file()
    try:
        client = Client(scheduler_file=str(target), timeout=timeout) if by_file else Client(address, timeout=timeout)
    except ValueError as exc:
        raise SchedulerUnavailable(f"--scheduler {address}: neither a scheduler address (tcp://host:port) nor an existing "
                                   f"scheduler file ({exc})") from None
    except (OSError, TimeoutError) as exc:
        raise SchedulerUnavailable(f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s "
                                   f"({type(exc).__name__}: {exc})") from None
    except AssertionError as exc:  # distributed's client thread did not start its event loop within 10 s
        raise SchedulerUnavailable(f"--scheduler {address}: the Dask client could not start its event loop "
                                   f"(distributed's AssertionError {exc!r}; is the machine overloaded?)") from None
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        client.close()
        raise SchedulerUnavailable(f"--scheduler {address}: the scheduler has no worker after {timeout:g} s "
                                   f"({type(exc).__name__}: {exc})") from None
    return client


@contextmanager
def scheduler_executor(address: str, timeout: float | None = None):
    """``with scheduler_executor("tcp://host:8786") as executor:`` the cluster's
    :class:`concurrent.futures.Executor` (``Client.get_executor()``); the client closes on exit."""
    client = connect(address, timeout)
    try:
        yield client.get_executor()
    finally:
        client.close()
