"""Many independent tasks at once: local worker processes or a Dask cluster.

:func:`parallel_map` runs ``function(item, **common)`` for every item and
returns the results in the order of the items. With ``scheduler=None`` the
tasks run on ``workers`` local processes: forked where the OS can (a
``multiprocessing`` pool fed one task at a time, see LOCAL_BACKEND), else
through joblib's default pool, loky; ``workers=1`` runs them in this process,
one after the other. (A forked worker copies the parent; from a process that
runs threads of its own, such as a Dask client, prefer ``scheduler``.) With
``scheduler="tcp://HOST:PORT"`` (or a :class:`gcal.planning.scheduler.Scheduler`,
which also says how long connecting may take) a ``distributed.Client``
connects to that Dask scheduler within a deadline (:mod:`gcal.planning.scheduler`)
and a joblib call runs the tasks on its workers
(``joblib.parallel_config(backend="dask")``). The results do not depend on
the backend or the number of workers as long as each task draws its random
numbers from its own seeded generator (``np.random.default_rng([seed, task])``),
never from a generator shared between tasks.

Each task runs with BLAS limited to one thread: the parallelism is across
tasks, and several BLAS threads per worker on a shared machine only fight
for the same cores. (In this process and in forked workers the limit is set
once for all the tasks; on loky and Dask workers, which outlive the call,
once per task.)
"""
import multiprocessing
import os

from threadpoolctl import threadpool_limits

from gcal.errors import GcalInputError
from gcal.planning.scheduler import check_scheduler, connect  # noqa: F401 (check_scheduler is part of this module's API)

# Local workers are forked where the OS can: a forked worker starts in milliseconds with gcal already
# imported, where a fresh interpreter (loky, joblib's default) needs 1-2 s to import gtsam; the tasks
# are pure functions of their arguments. The fork pool is multiprocessing's own, fed one task at a time
# (Pool.imap): no worker waits for another at the end of a block of tasks, and the progress is per task.
LOCAL_BACKEND = "fork" if "fork" in multiprocessing.get_all_start_methods() else "loky"


def available_cores() -> int:
    """Cores this process may run on (the CPU affinity where the OS tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:   # not on Linux
        return os.cpu_count() or 1


def check_workers(workers) -> int:
    """``workers`` as a positive int; ``None`` means all available cores."""
    if workers is None:
        return available_cores()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise GcalInputError(f"--workers must be an integer >= 1, got {workers!r}")
    return workers


def _call(function, item, common):
    with threadpool_limits(limits=1):
        return function(_own_copies(item), **common)


def _own_copies(item):
    """``item`` with each numpy array in it (or in its tuple) copied to memory of its own.

    A Dask worker may hand an array over in place in the buffer it arrived
    in, at an address numpy's vectorised loops do not align to; they then
    round differently (1e-12 relative with dask 2024.1), and the numbers
    would depend on the backend.
    """
    import numpy as np
    if isinstance(item, np.ndarray):
        return np.array(item, order="C")
    if isinstance(item, tuple):
        return tuple(_own_copies(x) for x in item)
    return item


def parallel_map(function, items, *, workers: int | None = 1, scheduler: str | None = None, progress=None,
                 **common) -> list:
    """``[function(item, **common) for item in items]``, computed in parallel, in the order of ``items``.

    ``function`` must be a module-level function (it is pickled to the
    workers), and ``common`` its keyword arguments shared by every task.
    ``workers``: local processes (``None``: all available cores; ignored with
    a ``scheduler``). ``scheduler``: address of a Dask scheduler,
    ``tcp://HOST:PORT``, or a :class:`gcal.planning.scheduler.Scheduler`. ``progress()`` is called once per finished task.
    Raises :class:`GcalInputError` for a bad ``workers`` or ``scheduler``,
    or a scheduler that cannot be reached.
    """
    scheduler = check_scheduler(scheduler)
    n_jobs = check_workers(workers)
    items = list(items)
    # Inside a worker (a daemonic process, which may not start processes of its own): one after the other.
    if scheduler is None and (n_jobs == 1 or len(items) <= 1 or multiprocessing.current_process().daemon):
        with threadpool_limits(limits=1):
            return _collect((function(item, **common) for item in items), progress)
    if scheduler is None and LOCAL_BACKEND == "fork":
        return _forked(function, items, common, min(n_jobs, len(items)), progress)
    import joblib       # here, not at the top: about 0.1 s that a local run need not wait for
    tasks = (joblib.delayed(_call)(function, item, common) for item in items)
    if scheduler is None:
        return _collect(joblib.Parallel(n_jobs=min(n_jobs, len(items)), return_as="generator")(tasks), progress)
    client = connect(scheduler)
    try:
        with joblib.parallel_config(backend="dask"):
            return _collect(joblib.Parallel(return_as="generator")(tasks), progress)
    finally:
        client.close()


_TASK = None      # in a forked worker: (function, common) of the parallel_map that forked it


def _set_task(function, common):
    global _TASK
    _TASK = function, common


def _run_task(item):
    function, common = _TASK
    return function(item, **common)


def _forked(function, items, common, processes: int, progress) -> list:
    """The results of ``function(item, **common)`` in item order, from ``processes`` forked workers.

    ``function`` and ``common`` reach the workers through the fork (not
    pickled per task); the workers inherit this process's limit of one BLAS
    thread, set once around the pool's life.
    """
    with threadpool_limits(limits=1), \
            multiprocessing.get_context("fork").Pool(processes, _set_task, (function, common)) as pool:
        return _collect(pool.imap(_run_task, items), progress)


def _collect(results, progress):
    out = []
    for result in results:
        out.append(result)
        if progress is not None:
            progress()
    return out
