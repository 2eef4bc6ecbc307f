"""Worker processes for batch work: each worker is fed one task at a time through its own pipe (no bpy).

Contract
--------
``run(tasks, jobs, work, on_result, lost, cleanup, name)`` returns ``[work(task) for task in tasks]``, computed
in ``jobs`` worker processes (``spawn`` context), in task order; ``on_result(result)`` is called in the parent
after each, in completion order.

* ``work`` is pickled once per worker: a module-level function or a ``functools.partial`` of one. Workers
  import the modules that define it and this one, never the parent's ``__main__`` (a console script without
  an ``if __name__ == "__main__"`` guard, or Blender's own startup, would otherwise run again in each).
* A worker that dies (a crash in a decoder, a kill) fails only the task it held: its result is
  ``lost(task, exitcode)``, ``cleanup(task)`` is called, and a fresh worker takes over the remaining tasks.
* Interrupts: Ctrl+C reaches the whole process group; workers ignore SIGINT and the parent alone decides.
  When the parent is interrupted (``KeyboardInterrupt`` or any other exception, raised from its waits or from
  ``on_result``) no further task is handed out and every worker is sent SIGTERM, which a worker turns into an
  exception inside its current ``work`` (so a write in progress removes its temporary file) and then exits;
  a worker still alive after 10 s is killed. Once every worker is gone, ``cleanup(task)`` is called for each
  task without a result, then the exception propagates. No worker outlives ``run``.
* No helper thread runs in the parent (unlike ``concurrent.futures``), so an interrupt ends in a known state
  and nothing is left that could keep the interpreter from exiting.
"""

import contextlib
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import time

_STOP_SECONDS = 10


def run(tasks, jobs, work, on_result, lost, cleanup, name="bumplab-worker"):
    context = multiprocessing.get_context("spawn")
    results = [None] * len(tasks)
    done = [False] * len(tasks)  # `work` may return None
    queue = list(range(len(tasks)))[::-1]
    workers = {}  # parent end of the pipe -> [process, index of the task it holds, or None]
    try:
        while queue or any(k is not None for _, k in workers.values()):
            _reap(workers, tasks, results, done, on_result, lost, cleanup)
            for conn, (_, k) in list(workers.items()):
                if k is None:
                    _feed(conn, workers, tasks, queue)
            while queue and len(workers) < jobs:
                _feed(_start_worker(context, workers, work, name), workers, tasks, queue)
            busy = [conn for conn, (_, k) in workers.items() if k is not None]
            if not busy:
                continue
            ready = multiprocessing.connection.wait(busy + [workers[conn][0].sentinel for conn in busy])
            for conn in busy:
                if conn not in ready:
                    continue
                try:
                    result = conn.recv()
                except (EOFError, OSError):
                    continue  # it died holding the task: `_reap` fails that task
                results[workers[conn][1]] = result
                done[workers[conn][1]] = True
                workers[conn][1] = None
                on_result(result)
        for conn in workers:
            try:
                conn.send(None)
            except OSError:
                pass
        for process, _ in workers.values():
            process.join(_STOP_SECONDS)
        return results
    except BaseException:
        _stop([process for process, _ in workers.values()])
        # A worker cleans up its own write, but one killed, or signalled twice, cannot: once every worker is
        # gone, what the unfinished tasks may have left goes too.
        for k, task in enumerate(tasks):
            if not done[k]:
                cleanup(task)
        raise
    finally:
        for conn, (process, _) in workers.items():
            conn.close()
            if process.is_alive():
                process.kill()
                process.join()


def _start_worker(context, workers, work, name):
    parent_end, child_end = context.Pipe()
    with _main_module_hidden():
        process = context.Process(target=_worker_main, args=(child_end, work), daemon=True, name=name)
        process.start()
    child_end.close()
    workers[parent_end] = [process, None]
    return parent_end


def _feed(conn, workers, tasks, queue):
    """Give the worker on ``conn`` the next task, if any is left."""
    if not queue:
        return
    k = queue.pop()
    try:
        conn.send(tasks[k])
    except OSError:
        queue.append(k)  # the worker is gone: `_reap` removes it, another takes the task
        return
    workers[conn][1] = k


def _reap(workers, tasks, results, done, on_result, lost, cleanup):
    """Drop dead workers; the task a dead worker held fails (its own fault, not the batch's)."""
    for conn, (process, k) in list(workers.items()):
        if process.is_alive():
            continue
        del workers[conn]
        conn.close()
        if k is not None and not done[k]:
            results[k] = lost(tasks[k], process.exitcode)
            done[k] = True
            cleanup(tasks[k])
            on_result(results[k])


# --- in the worker ------------------------------------------------------------------------------

class _Terminated(BaseException):
    """Raised inside a worker by SIGTERM, so the current write cleans up after itself."""


_busy = False


def _on_worker_sigterm(signum, frame):
    if _busy:
        raise _Terminated()
    os._exit(128 + signum)


def _worker_main(conn, work):
    # Ctrl+C reaches the whole process group; the parent alone decides, and then sends SIGTERM.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_worker_sigterm)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if task is None:
            return
        conn.send(_work(work, task))


def _work(work, task):
    global _busy
    _busy = True
    try:
        return work(task)
    except _Terminated:
        os._exit(128 + signal.SIGTERM)  # after the work's own cleanup (a write removed its temporary file)
    finally:
        _busy = False


@contextlib.contextmanager
def _main_module_hidden():
    """Spawned workers re-run the parent's ``__main__`` unless it is hidden from them; a console
    script (``bin/bumplab``, no ``if __name__ == "__main__"`` guard) or Blender's own startup
    would run again in every worker. The work itself is importable by name."""
    main = sys.modules.get("__main__")
    saved = {name: getattr(main, name) for name in ("__file__", "__spec__") if hasattr(main, name)}
    try:
        for name in saved:
            if name == "__file__":
                del main.__file__
            else:
                main.__spec__ = None
        yield
    finally:
        for name, value in saved.items():
            setattr(main, name, value)


def _stop(processes):
    for process in processes:
        if process.is_alive():
            try:
                os.kill(process.pid, signal.SIGTERM)
            except OSError:
                pass
    deadline = time.monotonic() + _STOP_SECONDS
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join()
