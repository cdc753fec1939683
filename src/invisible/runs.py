"""Run folders: the one on-disk layout every command writes, with atomic writes and resume.

Layout::

    RUN/
      config.yaml      fully resolved configuration (seeds included)
      metrics.json     aggregated + per-item metrics;  metrics.csv  one row per item
      figures/         PNG figures
      artifacts/       arrays, images, tensors the run produced
      checkpoints/     optimiser state for resume
      log.txt          one line per event, appended
      versions.yaml    python, platform, packages, git commit, threads, seeds of the latest start

When a CLI command makes the run, ``config.yaml`` also holds ``cli: {command, options}`` (every option of
the invocation, resolved), so ``invisible COMMAND --config RUN/config.yaml`` runs it again; that section
may change between a run and its resumption.

Every file is written to a temporary name in the same folder and then renamed, so a crash never leaves
a half-written file. Opening an existing folder with the same configuration resumes it; a different
configuration is refused with a message naming the first differing key.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ._checks import InvisibleError

SUBFOLDERS = ("figures", "artifacts", "checkpoints")
CLI_KEY = "cli"
"""Top-level key of ``config.yaml`` holding the CLI invocation (ignored when comparing configs on resume)."""
_INVOCATION: ContextVar[dict | None] = ContextVar("invisible_invocation", default=None)


class RunConfigError(InvisibleError, ValueError):
    """A run folder exists with a different configuration."""


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(path)
    except BaseException:  # an error or a Ctrl-C mid-write: the old file stays, no temporary is left
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _plain(value: Any) -> Any:
    """Make a config/metrics value YAML/JSON friendly (tuples -> lists, numpy/Path -> Python, NaN -> None)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _first_difference(old: Any, new: Any, prefix: str = "") -> str | None:
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new)):
            diff = _first_difference(old.get(key), new.get(key), f"{prefix}{key}.")
            if diff:
                return diff
        return None
    return None if old == new else f"{prefix[:-1] or 'config'}: {old!r} before, {new!r} now"


@contextmanager
def cli_invocation(command: str, options: Mapping[str, Any], out: str | Path | None) -> Iterator[dict]:
    """While active, the run folder at ``out`` (or, with ``out`` None, the first one created) records
    ``{command, options}`` under :data:`CLI_KEY` of its ``config.yaml``. Yields the record; its
    ``"claimed"`` entry says whether a run folder took it."""
    record = {"command": command, "options": _plain(dict(options)),
              "out": None if out is None else Path(out).resolve(), "claimed": False}
    token = _INVOCATION.set(record)
    try:
        yield record
    finally:
        _INVOCATION.reset(token)


def _claim_invocation(root: Path) -> dict | None:
    record = _INVOCATION.get()
    if record is None or record["claimed"] or record["out"] not in (None, root.resolve()):
        return None
    record["claimed"] = True
    return {"command": record["command"], "options": record["options"]}


def write_versions(root: Path, config: Mapping[str, Any], log=None) -> None:
    """Write ``root/versions.yaml`` (see :mod:`invisible.versions`); log what changed."""
    from .versions import changed, run_versions

    path = root / "versions.yaml"
    new = _plain(run_versions(config))
    if path.is_file() and log is not None:
        try:
            diff = changed(yaml.safe_load(path.read_text()) or {}, new)
        except yaml.YAMLError:
            diff = ["versions.yaml was unreadable"]
        if diff:
            log("versions changed since the last start: " + "; ".join(diff))
    atomic_write_text(path, yaml.safe_dump(new, sort_keys=False))


class RunFolder:
    """A run folder (see the module docstring). Create it with the resolved config of the command.

    Args:
        root: the folder; created if missing.
        config: the fully resolved configuration (plain values); written to ``config.yaml``.
        resume_ignore: top-level config keys that may change between a run and its resumption (for example
            the number of steps, to extend a run).
        added_keys: top-level keys a command gained after runs were made, each with the value that an old
            config without it meant; an old ``config.yaml`` lacking one is read as holding that value, so
            run folders from before the option still resume.
    """

    def __init__(self, root: str | Path, config: Mapping[str, Any],
                 resume_ignore: Iterable[str] = (), added_keys: Mapping[str, Any] | None = None) -> None:
        self.root = Path(root)
        self.config = _plain(dict(config))
        invocation = _claim_invocation(self.root)
        if invocation is not None:
            self.config[CLI_KEY] = invocation
        self.root.mkdir(parents=True, exist_ok=True)
        for sub in SUBFOLDERS:
            (self.root / sub).mkdir(exist_ok=True)
        cfg_path = self.root / "config.yaml"
        self.resumed = cfg_path.is_file()
        if self.resumed:
            old = {**_plain(dict(added_keys or {})), **(yaml.safe_load(cfg_path.read_text()) or {})}
            ignore = {*resume_ignore, CLI_KEY}
            diff = _first_difference({k: v for k, v in old.items() if k not in ignore},
                                     {k: v for k, v in self.config.items() if k not in ignore})
            if diff:
                raise RunConfigError(f"{self.root} holds a run with another configuration ({diff}); "
                                     "pass a new --out folder or delete the old one")
        atomic_write_text(cfg_path, yaml.safe_dump(self.config, sort_keys=False))
        self.log("resumed" if self.resumed else "started")
        write_versions(self.root, self.config, self.log)

    @property
    def figures(self) -> Path:
        return self.root / "figures"

    @property
    def artifacts(self) -> Path:
        return self.root / "artifacts"

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    def log(self, message: str) -> None:
        """Append one timestamped line to ``log.txt``."""
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime())
        with open(self.root / "log.txt", "a", encoding="utf-8") as f:
            f.write(f"{stamp} {message}\n")

    def write_json(self, name: str, obj: Any) -> Path:
        return atomic_write_text(self.root / name, json.dumps(_plain(obj), indent=2) + "\n")

    def write_csv(self, name: str, rows: list[Mapping[str, Any]]) -> Path:
        """Rows of flat dicts -> CSV with the union of their keys as header (first-seen order)."""
        fields: list[str] = []
        for r in rows:
            fields.extend(k for k in r if k not in fields)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=fields)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: _plain(v) for k, v in r.items()})
        return atomic_write_text(self.root / name, buf.getvalue())

    def save_npy(self, name: str, array: np.ndarray) -> Path:
        buf = io.BytesIO()
        np.save(buf, np.asarray(array))
        return atomic_write_bytes(self.artifacts / name, buf.getvalue())


__all__ = ["CLI_KEY", "SUBFOLDERS", "RunConfigError", "RunFolder", "atomic_write_bytes", "atomic_write_text",
           "cli_invocation", "write_versions"]
