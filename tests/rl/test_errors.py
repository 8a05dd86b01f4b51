"""The collection errors carry what the recipe's one line names: the worker and its PID."""

from vbc_trl.rl.errors import CollectorWorkerError, RayAddressError


def test_worker_error_names_the_worker_and_pid():
    err = CollectorWorkerError("collector worker 1 died", worker=1, pid=4242)
    assert (err.worker, err.pid, str(err)) == (1, 4242, "collector worker 1 died")
    assert isinstance(err, RuntimeError)
    assert CollectorWorkerError("x", worker=0).pid is None


def test_address_error_is_a_connection_error():
    assert isinstance(RayAddressError("unreachable"), ConnectionError)
