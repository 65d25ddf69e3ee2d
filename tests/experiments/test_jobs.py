"""A job in a worker process runs its numba kernels on one thread, without touching the env."""

import os

import numba

from lifelong_manip.experiments import lifelong


def test_a_job_runs_on_one_numba_thread_and_leaves_numba_num_threads_alone(monkeypatch):
    # Changing NUMBA_NUM_THREADS once numba's threads run makes the next
    # compilation raise (a baseline job after a proposed one, kernels cached).
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    seen = {}

    def fake_run(job, queue):
        seen["threads"] = numba.get_num_threads()
        return 7

    monkeypatch.setattr(lifelong, "_run_job", fake_run)
    before = numba.get_num_threads()
    try:
        assert lifelong._job_entry(("job", None)) == 7
        assert seen["threads"] == 1
        assert "NUMBA_NUM_THREADS" not in os.environ
    finally:
        numba.set_num_threads(before)
