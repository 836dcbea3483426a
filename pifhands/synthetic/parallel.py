"""Rendering many synthetic images in worker processes, results in image order, with a progress bar.

Workers are started with the 'spawn' method (safe beside threads, e.g. PyTorch's, in the
parent), so a job must be a module-level function and its task and result picklable. Each
image depends only on its own seed, so the results equal those of an in-process loop.
"""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable, Iterator, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")

#: with the default worker count, each worker gets at least this many images: starting a worker
#: costs about as much as rendering them, so small sets are rendered in this process
MIN_TASKS_PER_WORKER = 16


def default_workers() -> int:
    """The number of worker processes used when none is asked for: one per CPU."""
    return os.cpu_count() or 1


def resolve_workers(workers: int | None, n_tasks: int) -> int:
    """The worker count for `n_tasks` tasks: `workers` if given, else one per CPU but at least
    `MIN_TASKS_PER_WORKER` tasks each; never more than there are tasks, at least 1."""
    if workers is not None and workers < 1:
        raise ValueError(f"the number of render workers must be >= 1, got {workers}")
    if workers is None:
        return max(1, min(default_workers(), n_tasks // MIN_TASKS_PER_WORKER))
    return max(1, min(int(workers), n_tasks))


def _init_worker() -> None:
    """One OpenCV thread per worker: the processes already use the cores."""
    import cv2

    cv2.setNumThreads(1)


def _chunk_size(n_tasks: int, workers: int) -> int:
    """Tasks handed to a worker at once: few round trips, yet a smooth progress bar."""
    return max(1, min(8, n_tasks // (8 * workers)))


def _in_workers(job: Callable[[T], R], tasks: Sequence[T], workers: int) -> Iterator[R]:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker) as pool:
        try:
            yield from pool.map(job, tasks, chunksize=_chunk_size(len(tasks), workers))
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def render_map(job: Callable[[T], R], tasks: Sequence[T], workers: int | None = None, *,
               progress: bool = False, desc: str = "synth") -> Iterator[R]:
    """`job(task)` for every task, yielded in task order.

    `workers` processes (None: see `resolve_workers`; 1: in this process, no workers started);
    `progress` shows a tqdm bar of the finished tasks. Workers are spawned: a script that
    calls this at its top level must guard that code with `if __name__ == "__main__":`.
    """
    n_workers = resolve_workers(workers, len(tasks))
    results: Iterable[R] = (map(job, tasks) if n_workers == 1 or len(tasks) <= 1
                            else _in_workers(job, tasks, n_workers))
    if progress:
        from tqdm import tqdm

        results = tqdm(results, total=len(tasks), desc=desc, unit="img")
    yield from results
