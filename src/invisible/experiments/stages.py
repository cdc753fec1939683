"""Stages: a pipeline of ordinary ``invisible`` commands, each writing its own run folder ``OUT/<name>``.

Used by ``invisible demo`` and ``invisible reproduce``. A stage is either a command line (``args``, run
in-process through the CLI exactly as typed) or a small Python step (``run``) that prepares inputs. The
runner:

- skips a stage whose folder holds ``.done`` written for the same arguments (a finished stage); a stage
  whose arguments changed, or that ``needs`` a stage that ran in this call, runs again (the command then
  resumes, extends, or refuses naming the key);
- reports a failing stage (non-zero exit or an exception) and goes on with the others; a stage that
  ``needs`` a failed or blocked stage is not started (``blocked``);
- never marks a failed stage done, so the next rerun retries it.
"""

from __future__ import annotations

import io
import json
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from contextlib import redirect_stderr
from dataclasses import dataclass
from pathlib import Path

from ..runs import atomic_write_text

DONE = ".done"
OUT_TOKEN = "{OUT}"
"""Stands for the pipeline's output folder in recorded arguments (so a moved folder still matches)."""


@dataclass(frozen=True)
class Stage:
    """One step of a pipeline writing the run folder ``out / name``.

    Exactly one of ``args`` (``args(out)`` gives the CLI arguments, e.g. ``["detect", "--demo", ...]``) and
    ``run`` (``run(out)`` does the work in Python) is set. ``needs`` names stages whose output it reads.
    """

    name: str
    what: str
    args: Callable[[Path], list[str]] | None = None
    run: Callable[[Path], None] | None = None
    needs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if (self.args is None) == (self.run is None):
            raise ValueError(f"stage {self.name}: give exactly one of args or run")

    def command(self, out: Path) -> list[str]:
        """The CLI arguments (``[]`` for a Python step), with ``out`` written as ``{OUT}``."""
        if self.args is None:
            return []
        root = str(out)
        return [OUT_TOKEN + a[len(root):] if a == root or a.startswith(root + "/") else a
                for a in self.args(out)]


@dataclass
class StageResult:
    """What happened to one stage: ``done`` (ran now), ``skipped`` (done before), ``failed``, ``blocked``."""

    name: str
    status: str
    seconds: float = 0.0
    error: str = ""
    folder: str = ""

    def as_dict(self) -> dict:
        return {"stage": self.name, "status": self.status, "seconds": round(self.seconds, 1),
                "error": self.error, "folder": self.folder}


class _Tee(io.TextIOBase):
    """Writes through to ``stream`` and keeps a copy (the failing command's one-line error)."""

    def __init__(self, stream) -> None:
        super().__init__()
        self.stream = stream
        self.kept: list[str] = []

    def write(self, s: str | bytes) -> int:
        if isinstance(s, bytes):  # click may hand over bytes
            s = s.decode("utf-8", "replace")
        self.kept.append(s)
        return self.stream.write(s)

    def flush(self) -> None:
        self.stream.flush()

    def last_error(self) -> str:
        lines = [ln.strip() for ln in "".join(self.kept).splitlines() if ln.strip()]
        errors = [ln for ln in lines if ln.startswith("error:")]
        return (errors or lines or [""])[-1]


def _marker(stage: Stage, out: Path) -> dict:
    return {"stage": stage.name, "args": stage.command(out)}


def is_done(stage: Stage, out: Path) -> bool:
    """True when ``out/<name>/.done`` records the same arguments as ``stage`` has now."""
    path = Path(out) / stage.name / DONE
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text()) == _marker(stage, Path(out))
    except json.JSONDecodeError:  # a marker from before the arguments were recorded: trust it
        return True


def _invoke(stage: Stage, out: Path) -> str:
    """Run one stage; returns '' on success, else a one-line reason."""
    from ..cli import app

    tee = _Tee(sys.stderr)
    try:
        with redirect_stderr(tee):
            if stage.run is not None:
                stage.run(out)
                return ""
            code = app(stage.args(out), standalone_mode=False)
    except SystemExit as exc:  # a command that exits (typer.Exit is returned, not raised, here)
        code = exc.code
    except Exception as exc:  # noqa: BLE001 - a failing stage is reported and the pipeline goes on
        traceback.print_exc(file=sys.stderr)
        return f"{type(exc).__name__}: {exc}".splitlines()[0]
    if code not in (None, 0):
        return tee.last_error() or f"exit status {code}"
    return ""


def run_stages(stages: Sequence[Stage], out: Path, echo: Callable[[str], None] = print) -> list[StageResult]:
    """Run ``stages`` in order into ``out`` (see the module docstring); one :class:`StageResult` each."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, StageResult] = {}
    for i, st in enumerate(stages, 1):
        head = f"[{i}/{len(stages)}] {st.name}"
        folder = out / st.name
        fresh = [n for n in st.needs if n in results and results[n].status == "done"]
        if is_done(st, out) and not fresh:
            echo(f"{head}: done before, skipped")
            results[st.name] = StageResult(st.name, "skipped", folder=str(folder))
            continue
        bad = [n for n in st.needs if n in results and results[n].status in ("failed", "blocked")]
        if bad:
            echo(f"{head}: not started, it needs {', '.join(bad)}")
            results[st.name] = StageResult(st.name, "blocked", error=f"needs {', '.join(bad)}")
            continue
        echo(f"{head}: {st.what}" + (f" (again: {', '.join(fresh)} ran now)" if is_done(st, out) else ""))
        t0 = time.perf_counter()
        error = _invoke(st, out)
        seconds = time.perf_counter() - t0
        if error:
            echo(f"{head}: FAILED after {seconds:.0f} s: {error}")
            results[st.name] = StageResult(st.name, "failed", seconds, error, str(folder))
            continue
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(folder / DONE, json.dumps(_marker(st, out)) + "\n")
        echo(f"{head}: done in {seconds:.0f} s")
        results[st.name] = StageResult(st.name, "done", seconds, folder=str(folder))
    return [results[st.name] for st in stages]


def run_folders(stages: Sequence[Stage], out: Path) -> list[Path]:
    """The stages' folders that are run folders (hold ``config.yaml``), in stage order."""
    return [Path(out) / st.name for st in stages if (Path(out) / st.name / "config.yaml").is_file()]


__all__ = ["DONE", "OUT_TOKEN", "Stage", "StageResult", "is_done", "run_folders", "run_stages"]
