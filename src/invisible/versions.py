"""What a run ran on: Python, platform, package versions, the git commit, thread counts and seeds.

:class:`~invisible.runs.RunFolder` writes :func:`run_versions` to ``versions.yaml`` each time a
run starts or resumes (and logs what changed since the last start), so a number in a run folder can be traced
to the code and libraries that made it.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
import sys
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("invisible", "torch", "numpy", "captum", "kornia", "anny", "mitsuba", "moderngl", "viser",
            "newton", "warp-lang", "mediapipe", "ray", "typer", "pyyaml")
"""Distributions whose versions are recorded (None when not installed)."""

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "INVISIBLE_TEST_THREADS")


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def git_state() -> dict[str, Any] | None:
    """``{"commit": sha, "dirty": bool}`` of the checkout this package is imported from (None outside one)."""
    root = next((p for p in Path(__file__).resolve().parents if (p / ".git").exists()), None)
    if root is None:
        return None
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": sha, "dirty": bool(dirty)}


def _threads() -> dict[str, Any]:
    out: dict[str, Any] = {"cpu_count": os.cpu_count()}
    torch = sys.modules.get("torch")
    if torch is not None:  # importing torch only to read its thread counts would cost seconds
        out["torch"] = torch.get_num_threads()
        out["torch_interop"] = torch.get_num_interop_threads()
    out.update({k: os.environ[k] for k in THREAD_VARIABLES if k in os.environ})
    return out


def _seeds(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Every config value whose key contains ``seed`` (nested keys joined with dots)."""
    found: dict[str, Any] = {}
    for key, value in config.items():
        if not prefix and key == "cli":  # the invocation repeats the config's own values
            continue
        if isinstance(value, Mapping):
            found.update(_seeds(value, f"{prefix}{key}."))
        elif "seed" in str(key):
            found[f"{prefix}{key}"] = value
    return found


def run_versions(config: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The record written to ``versions.yaml``: python, platform, packages, git, threads, device, seeds.

    ``seeds`` lists the run's seeds found in ``config`` (every key containing "seed"; the run's data, order
    and augmentations are functions of them).
    """
    torch = sys.modules.get("torch")
    device: dict[str, Any] = {}
    if torch is not None:
        device["cuda"] = torch.version.cuda
        if torch.cuda.is_available():
            device["gpu"] = torch.cuda.get_device_name(0)
    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "packages": {name: _version(name) for name in PACKAGES},
        "git": git_state(),
        "threads": _threads(),
        "device": device,
        "argv": list(sys.argv),
        "seeds": _seeds(config or {}),
    }


def changed(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``name before -> now`` for the packages, git commit and Python that differ between two records."""
    out = []
    for name in sorted(set(old.get("packages") or {}) | set(new.get("packages") or {})):
        a, b = (old.get("packages") or {}).get(name), (new.get("packages") or {}).get(name)
        if a != b:
            out.append(f"{name} {a} -> {b}")
    a, b = (old.get("git") or {}).get("commit"), (new.get("git") or {}).get("commit")
    if a != b:
        out.append(f"git {str(a)[:10]} -> {str(b)[:10]}")
    if old.get("python") != new.get("python"):
        out.append(f"python {old.get('python')} -> {new.get('python')}")
    return out


__all__ = ["PACKAGES", "changed", "git_state", "run_versions"]
