"""one_blas_thread: one BLAS thread inside, the caller's setting restored by the last exit."""

import threading

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from mocap_core.kernels.blas import one_blas_thread


def _blas_threads() -> set[int]:
    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


@pytest.fixture
def two_blas_threads():
    with threadpool_limits(limits=2, user_api="blas"):
        if _blas_threads() != {2}:
            pytest.skip("BLAS here cannot run two threads")
        yield


def test_nested_entries_keep_one_thread_until_the_outermost_exit(two_blas_threads):
    with one_blas_thread():
        assert _blas_threads() == {1}
        with one_blas_thread():
            assert _blas_threads() == {1}
        assert _blas_threads() == {1}  # the inner exit did not restore
    assert _blas_threads() == {2}


def test_a_decorated_function_runs_with_one_thread(two_blas_threads):
    @one_blas_thread()
    def inside():
        return _blas_threads()

    assert inside() == {1}
    assert _blas_threads() == {2}


def test_a_helper_thread_leaving_does_not_restore_under_the_caller(two_blas_threads):
    # threadpoolctl lets the thread that set the limit control OpenBLAS until it restores it
    with one_blas_thread():

        def enter_and_leave():
            with one_blas_thread():
                pass

        helper = threading.Thread(target=enter_and_leave)
        helper.start()
        helper.join(10)
        assert _blas_threads() == {1}
    assert _blas_threads() == {2}


def test_an_error_inside_still_restores(two_blas_threads):
    with pytest.raises(ZeroDivisionError), one_blas_thread():
        raise ZeroDivisionError
    assert _blas_threads() == {2}
