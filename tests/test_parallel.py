"""Parallel runs: the numbers are the same whatever the backend and the number of workers."""
import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from gcal.planning import parallel
from gcal.cli import main
from gcal.errors import GcalInputError
from gcal.io.methods import MethodSpec
from gcal.planning.monte_carlo import montecarlo
from gcal.planning.plan import candidate_information, sample_candidates
from gcal.model.robot import TABLE_1
from tests.tolerances import rounding


def _draw(task, *, seed, size):
    """A task with its own generator, and some BLAS work."""
    rng = np.random.default_rng([seed, task])
    A = rng.normal(size=(size, size))
    return float(np.linalg.det(A @ A.T + np.eye(size))), rng.normal(size=3)


def test_local_workers_give_the_serial_numbers_in_order():
    serial = parallel.parallel_map(_draw, range(12), workers=1, seed=3, size=20)
    two = parallel.parallel_map(_draw, range(12), workers=2, seed=3, size=20)
    assert [s[0] for s in serial] == [t[0] for t in two]
    for s, t in zip(serial, two):
        np.testing.assert_array_equal(s[1], t[1])


def _blas_threads(task):
    return sorted({pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"})


@pytest.mark.parametrize("workers", [1, 2])
def test_tasks_run_with_one_blas_thread_and_the_caller_keeps_its_own(workers):
    with threadpool_limits(limits=2, user_api="blas"):
        assert _blas_threads(None) == [2]
        assert parallel.parallel_map(_blas_threads, range(4), workers=workers) == [[1]] * 4
        assert _blas_threads(None) == [2]


def _nested(task, *, seed):
    return parallel.parallel_map(_draw, [task, task + 1], workers=2, seed=seed, size=5)


def _bad(task):
    if task == 3:
        raise GcalInputError(f"task {task} is bad")
    return task


def test_a_parallel_map_inside_a_worker_runs_in_that_worker_and_a_task_error_reaches_the_caller():
    serial = parallel.parallel_map(_nested, range(3), workers=1, seed=4)
    two = parallel.parallel_map(_nested, range(3), workers=2, seed=4)
    assert [[r[0] for r in s] for s in serial] == [[r[0] for r in t] for t in two]
    with pytest.raises(GcalInputError, match="task 3 is bad"):
        parallel.parallel_map(_bad, range(6), workers=2)


def test_montecarlo_with_two_workers_equals_the_serial_run():
    spec = MethodSpec("position")
    a = montecarlo(TABLE_1, spec, 6, seed=2, workers=1)
    b = montecarlo(TABLE_1, spec, 6, seed=2, workers=2)
    np.testing.assert_array_equal(a.nees, b.nees)
    np.testing.assert_array_equal(a.rms_error, b.rms_error)
    np.testing.assert_array_equal(a.predicted_std, b.predicted_std)


def test_bad_workers_and_scheduler_are_bad_input(capsys):
    for bad in (0, -1, 1.5, True):
        with pytest.raises(GcalInputError, match="--workers"):
            parallel.check_workers(bad)
    for bad in ("localhost:8786", "tcp://host", "tcp://host:99999", "http://host:8786"):
        with pytest.raises(GcalInputError, match="--scheduler"):
            parallel.check_scheduler(bad)
    code = main(["montecarlo", "--method", "position", "--trials", "4", "--workers", "0"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("gcal: error: --workers") and len(err.strip().splitlines()) == 1


def test_an_unreachable_scheduler_is_one_line_of_error(capsys):
    code = main(["montecarlo", "--method", "position", "--trials", "4", "--scheduler", "tcp://127.0.0.1:9",
                 "--scheduler-timeout", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot connect" in err and len(err.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c


def test_a_dask_cluster_gives_the_serial_numbers(cluster):
    spec = MethodSpec("position")
    serial = montecarlo(TABLE_1, spec, 6, seed=4, workers=1)
    dask = montecarlo(TABLE_1, spec, 6, seed=4, scheduler=cluster.scheduler_address)
    np.testing.assert_array_equal(serial.nees, dask.nees)
    np.testing.assert_array_equal(serial.rms_error, dask.rms_error)
    locked = MethodSpec("locked", locked=("U1", "S4"))
    candidates = sample_candidates(TABLE_1, locked, 2500, np.random.default_rng(0))
    names = [f"xA{i}" for i in range(3, 7)] + ["qoff1", "qoff2"]
    a = candidate_information(TABLE_1, locked, candidates, names, workers=1)
    b = candidate_information(TABLE_1, locked, candidates, names, scheduler=cluster.scheduler_address)
    # Equal to rounding, not bit for bit: with some numpy and dask releases (numpy 1.24, dask 2023.6) a worker
    # holds arrays where numpy's vectorised loops round differently. Each entry of F comes out of a pose
    # elimination of a few hundred operations on values up to max |F|: 1024 EPS max |F| bounds their rounding.
    np.testing.assert_allclose(a.F, b.F, rtol=0, atol=rounding(np.abs(a.F).max(), factor=1024))


def test_montecarlo_cli_on_the_cluster_prints_the_serial_numbers(cluster, capsys):
    argv = ["montecarlo", "--method", "position", "--trials", "4", "--seed", "1"]
    assert main(argv + ["--workers", "1"]) == 0
    serial = capsys.readouterr().out
    assert main(argv + ["--scheduler", cluster.scheduler_address]) == 0
    assert capsys.readouterr().out == serial
