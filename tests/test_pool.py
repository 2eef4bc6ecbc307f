"""bake.pool on its own: results in task order, and an interrupt stops every worker (no bpy)."""

import math
import multiprocessing
import time

import pytest

from bumplab.bake import pool


def _no_loss(task, exitcode):
    raise AssertionError(f"a worker died on {task} ({exitcode})")


def test_results_come_back_in_task_order_from_several_workers():
    seen = []
    results = pool.run([16.0, 1.0, 81.0, 4.0, 9.0], 2, math.sqrt, seen.append, _no_loss, lambda task: None)
    assert results == [4.0, 1.0, 9.0, 2.0, 3.0]
    assert sorted(seen) == sorted(results)  # on_result once per result, in completion order
    assert [p for p in multiprocessing.active_children() if p.name == "bumplab-worker"] == []


def test_an_exception_in_the_parent_stops_the_workers_and_cleans_up_what_is_unfinished():
    cleaned = []

    def interrupt(result):
        raise KeyboardInterrupt  # as Ctrl+C would, while the other workers are busy

    with pytest.raises(KeyboardInterrupt):
        pool.run([0.0, 30.0, 30.0], 2, time.sleep, interrupt, _no_loss, cleaned.append)
    assert sorted(cleaned) == [30.0, 30.0]  # the finished task is not cleaned up, the unfinished ones are
    assert [p for p in multiprocessing.active_children() if p.name == "bumplab-worker"] == []
