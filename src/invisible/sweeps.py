"""Sweeps: many independent jobs (study runs, T-shirt losses, dataset shards), in this process or on Ray.

:func:`run_jobs` runs ``fn(**job)`` for each job. With ``ray=None`` (the default) the jobs run one after
another in this process; with ``ray="auto"`` a local Ray cluster is started (every CPU of this machine) and
each job is a Ray task; with ``ray=ADDRESS`` (``ray://host:10001`` or ``host:6379``) the jobs go to that
cluster. Either way the results are the same: every job is a pure function of its arguments (seeds
included), writes its own run folder, and threads are fixed per job (Ray gives each task one CPU and sets
``OMP_NUM_THREADS`` to it).

Jobs must be module-level functions of the package (workers import them by name) taking plain arguments
(paths as strings, configs as dicts); the network is loaded inside the job by name. Output folders must lie
on a file system every node sees (always true for a local cluster).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ._checks import InvisibleError, require_extra

RAY_EXTRA = "ray"
"""The optional extra that installs Ray (``pip install -e '.[ray]'``)."""


class SweepError(InvisibleError, RuntimeError):
    """A job of a sweep failed on a Ray worker with an error that is not an InvisibleError."""


def connect(address: str, purpose: str = "Running a sweep on Ray"):
    """Start (``"auto"``) or join (an address) a Ray cluster unless one is connected; returns the ``ray``
    module. Raises :class:`~invisible._checks.MissingExtraError` naming the extra when Ray is missing."""
    ray = require_extra("ray", RAY_EXTRA, purpose)
    if not ray.is_initialized():
        if address == "auto":  # Ray's own "auto" joins an existing cluster; ours starts a local one
            ray.init(address="local", include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    return ray


def run_jobs(fn: Callable[..., Any], jobs: Sequence[Mapping[str, Any]], *, ray: str | None = None,
             names: Sequence[str] | None = None, log: Callable[[str], None] | None = None,
             purpose: str = "Running a sweep on Ray") -> list[Any]:
    """``[fn(**job) for job in jobs]``, in this process (``ray=None``) or as Ray tasks (see the module).

    Args:
        fn: a module-level function of the package.
        jobs: keyword arguments of each call (plain, picklable values).
        ray: None, ``"auto"`` or a cluster address.
        names: a name per job for the log lines (default ``job K``).
        log: called with one line as each job starts (in process) or finishes (on Ray).
    Returns:
        the results in the order of ``jobs``.
    Raises:
        the job's own :class:`~invisible._checks.InvisibleError` (also from a Ray worker), or
        :class:`SweepError` naming the job for any other failure on a worker.
    """
    names = list(names) if names is not None else [f"job {k + 1}" for k in range(len(jobs))]
    if ray is None:
        results = []
        for k, job in enumerate(jobs):
            if log:
                log(f"[{k + 1}/{len(jobs)}] {names[k]}")
            results.append(fn(**job))
        return results
    rayc = connect(ray, purpose)
    task = rayc.remote(num_cpus=1)(fn)
    t0 = time.perf_counter()
    refs = [task.remote(**job) for job in jobs]
    index = {ref: k for k, ref in enumerate(refs)}
    results: list[Any] = [None] * len(jobs)
    pending = list(refs)
    while pending:
        done, pending = rayc.wait(pending, num_returns=1)
        k = index[done[0]]
        try:
            results[k] = rayc.get(done[0])
        except rayc.exceptions.RayTaskError as exc:
            for ref in pending:
                rayc.cancel(ref)
            cause = getattr(exc, "cause", None)
            if isinstance(cause, InvisibleError):
                raise cause from None
            first = str(cause or exc).strip().splitlines()[-1]
            raise SweepError(f"{names[k]} failed on a Ray worker: {first}") from None
        if log:
            log(f"[{len(jobs) - len(pending)}/{len(jobs)}] {names[k]} done on Ray "
                f"({time.perf_counter() - t0:.0f} s)")
    return results


__all__ = ["RAY_EXTRA", "SweepError", "connect", "run_jobs"]
