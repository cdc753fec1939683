"""Transitional alias of :mod:`invisible.sweeps` (see :mod:`invisible.experiments.runs`)."""

from ..sweeps import run_jobs  # noqa: F401
