"""Helpers shared by the benchmarks: timing, peak memory, worker subprocesses."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable


def set_threads(n: int) -> None:
    """Pin torch (and OpenMP) to ``n`` threads; call before heavy imports in a worker."""
    os.environ["OMP_NUM_THREADS"] = str(n)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import torch

    from invisible.runtime import tune_allocator

    tune_allocator()
    torch.set_num_threads(n)
    torch.set_num_interop_threads(1)


def median_time(fn: Callable[[], object], repeats: int = 7, warmup: int = 2,
                clock: Callable[[], float] = time.perf_counter) -> float:
    """Median seconds of ``fn()`` over ``repeats`` runs after ``warmup`` runs.

    ``clock``: ``time.perf_counter`` (wall) or ``time.process_time`` (this process's CPU time, which a
    busy machine disturbs less than wall time for single-threaded work)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = clock()
        fn()
        times.append(clock() - t)
    return statistics.median(times)


def peak_rss_mb() -> float:
    """This process's peak resident memory (VmHWM) in MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def run_worker(module: str, *args: str, env: dict[str, str] | None = None) -> dict:
    """Run ``python -m module --worker args...`` in a fresh process; it prints one JSON line last.

    ``env``: the worker's whole environment (default: this process's)."""
    env = {**(os.environ if env is None else env), "TF_CPP_MIN_LOG_LEVEL": "3"}
    out = subprocess.run([sys.executable, "-m", module, "--worker", *args], capture_output=True, text=True,
                         check=False, env=env)
    if out.returncode != 0:
        raise RuntimeError(f"{module} worker {args} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows)


def entry_point(worker: Callable[[list[str]], None], main: Callable[[int], object]) -> None:
    """A benchmark's ``__main__``: ``--worker ARGS...`` runs ``worker(ARGS)``, else ``main(threads)``."""
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        worker(sys.argv[2:])
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
