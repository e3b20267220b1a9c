"""monte_carlo(..., executor=): the runs split into chunks on any concurrent.futures executor,
including a real Dask cluster (a LocalCluster of two worker processes, started here).

The reference is the local run in one chunk: every run's seed is derived from (seed, run
index), so any chunking on any executor must give the same arrays bit for bit."""

import concurrent.futures

import numpy as np
import pytest

import onlinekf

PREDICTORS = {
    "β=1": {"beta": 1.0, "t_init": 20},
    "p=4": {"past_horizon": 4, "t_init": 20},
    "2-step": {"horizon": 2, "beta": 2.0, "t_init": 20},
}
KWARGS = dict(n_steps=150, runs=23, predictors=PREDICTORS, seed=5)


def _assert_same(result, reference):
    assert result.names == reference.names
    assert result.t_init == reference.t_init
    for name in reference.names:
        assert np.array_equal(result.regret[name], reference.regret[name]), name
        assert np.array_equal(result.square_loss[name], reference.square_loss[name]), name
    assert np.array_equal(result.regret_by_step["2-step"], reference.regret_by_step["2-step"])


@pytest.fixture(scope="module")
def reference():
    return onlinekf.monte_carlo(onlinekf.paper_system(), threads=1, **KWARGS)


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed", reason="the dask extra is not installed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def test_a_chunk_differs_from_its_neighbours(reference):
    # The comparison below could not pass by accident: the runs really differ.
    assert not np.array_equal(reference.regret["β=1"][0], reference.regret["β=1"][1])


@pytest.mark.parametrize("chunk_runs", [None, 1, 4, 23, 100])
def test_thread_pool_is_bit_identical_for_any_chunking(reference, chunk_runs):
    with concurrent.futures.ThreadPoolExecutor(max_workers=3) as pool:
        result = onlinekf.monte_carlo(onlinekf.paper_system(), threads=1, executor=pool, chunk_runs=chunk_runs,
                                      **KWARGS)
    _assert_same(result, reference)


def test_process_pool_is_bit_identical(reference):
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        result = onlinekf.monte_carlo(onlinekf.paper_system(), threads=1, executor=pool, chunk_runs=5, **KWARGS)
    _assert_same(result, reference)


def test_dask_cluster_is_bit_identical_and_reports_progress(reference, dask_client):
    # Both worker processes must be up, so the chunks really are spread.
    dask_client.wait_for_workers(2, timeout=60)
    assert len(dask_client.scheduler_info()["workers"]) == 2
    calls = []
    result = onlinekf.monte_carlo(onlinekf.paper_system(), threads=1, executor=dask_client.get_executor(),
                                  chunk_runs=3, progress=lambda done, total: calls.append((done, total)), **KWARGS)
    _assert_same(result, reference)
    # 23 runs in chunks of 3: eight chunks, reported as they complete.
    assert calls[0] == (0, 23) and calls[-1] == (23, 23)
    assert len(calls) == 1 + 8
    done = [d for d, _ in calls]
    assert all(b > a for a, b in zip(done, done[1:]))


def test_dask_cluster_with_inputs_and_closed_loop(dask_client):
    system = onlinekf.paper_system_with_input()
    gain = onlinekf.lqr_gain(system.A, system.B, np.eye(system.n), np.eye(system.q))
    kwargs = dict(n_steps=120, runs=7, seed=3, inputs="closed_loop", feedback=gain,
                  predictors={"in": {"kind": "input", "t_init": 20}, "out": {"t_init": 20}})
    local = onlinekf.monte_carlo(system, threads=1, **kwargs)
    remote = onlinekf.monte_carlo(system, threads=1, executor=dask_client.get_executor(), chunk_runs=2, **kwargs)
    for name in ("in", "out"):
        assert np.array_equal(remote.regret[name], local.regret[name])
    assert remote.inputs == "closed_loop"


def test_errors_from_a_worker_reach_the_caller(dask_client):
    # beta is checked by the compiled runner, in the worker; its ValueError is re-raised here.
    with pytest.raises(ValueError, match="beta"):
        onlinekf.monte_carlo(onlinekf.paper_system(), 50, 4, {"bad": {"beta": -1.0}},
                             executor=dask_client.get_executor())


@pytest.mark.parametrize("executor", [object(), 3])
def test_an_executor_without_submit_is_refused(executor):
    with pytest.raises(ValueError, match="executor must be a concurrent.futures.Executor"):
        onlinekf.monte_carlo(onlinekf.paper_system(), 50, 2, {"a": {"t_init": 20}}, executor=executor)


@pytest.mark.parametrize("chunk_runs", [0, -1, 1.5, "3"])
def test_chunk_runs_must_be_a_positive_integer(chunk_runs):
    with pytest.raises(ValueError, match="chunk_runs"):
        onlinekf.monte_carlo(onlinekf.paper_system(), 50, 2, {"a": {"t_init": 20}}, chunk_runs=chunk_runs)


def test_a_system_of_the_wrong_type_is_refused_before_submitting():
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        with pytest.raises(ValueError, match="system must be an onlinekf.LinearSystem, got ndarray"):
            onlinekf.monte_carlo(np.eye(3), 50, 2, {"a": {"t_init": 20}}, executor=pool)
