"""``invisible report``: one self-contained HTML page for one or more run folders.

For each run: its name and command, the metric tables (scalars from ``metrics.json`` and from any
``*/metrics.json`` below it, such as ``transfer/<estimator>/metrics.json``; lists of per-item rows as
tables), every PNG under ``figures/`` embedded as base64, and the resolved ``config.yaml`` folded away.
Nothing is linked: the file can be mailed or archived alone.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from .._checks import InvisibleError
from ..runs import atomic_write_text

MAX_TABLE_ROWS = 200
_CSS = """
body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.6em}h2{border-bottom:2px solid #ddd;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0 1.2em;font-size:13px}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}th{background:#f3f3f3}
td:first-child,th:first-child{text-align:left}
figure{display:inline-block;margin:.5em;vertical-align:top;max-width:100%}
figure img{max-width:520px;max-height:520px;border:1px solid #ddd}
figcaption{font-size:12px;color:#555}pre{background:#f7f7f7;padding:.8em;overflow:auto;font-size:12px}
nav a{margin-right:1em}
"""


class ReportError(InvisibleError, ValueError):
    """A report input is not a run folder."""


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "NaN"
        return f"{v:.4g}"
    if v is None:
        return "—"
    return html.escape(str(v))


def _scalars(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.extend(_scalars(v, key + "."))
        elif isinstance(v, (int, float, str, bool)) or v is None:
            out.append((key, v))
    return out


def _row_tables(d: dict, prefix: str = "") -> list[tuple[str, list[dict]]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, list) and v and all(isinstance(r, dict) for r in v):
            out.append((key, v))
        elif isinstance(v, dict):
            out.extend(_row_tables(v, key + "."))
    return out


def _table(rows: list[dict]) -> str:
    cols: list[str] = []
    for r in rows:
        cols.extend(k for k in r if k not in cols and not isinstance(r[k], (list, dict)))
    shown = rows[:MAX_TABLE_ROWS]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in cols) + "</tr>" for r in shown)
    more = f"<p>({len(rows) - len(shown)} more rows in the CSV)</p>" if len(rows) > len(shown) else ""
    return f"<table><tr>{head}</tr>{body}</table>{more}"


def _metrics_section(path: Path, root: Path) -> str:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        return f"<p>{html.escape(str(path))}: unreadable ({html.escape(str(exc))})</p>"
    title = html.escape(str(path.relative_to(root)))
    parts = [f"<h3>{title}</h3>"]
    if isinstance(data, dict):
        sc = _scalars(data)
        if sc:
            parts.append(_table([{"metric": k, "value": v} for k, v in sc]))
        for name, rows in _row_tables(data):
            parts.append(f"<h4>{html.escape(name)}</h4>{_table(rows)}")
    elif isinstance(data, list) and all(isinstance(r, dict) for r in data):
        parts.append(_table(data))
    return "\n".join(parts)


def figure_html(path: Path, root: Path) -> str:
    """One PNG embedded as base64 in a ``<figure>``, captioned with its path relative to ``root``."""
    data = base64.b64encode(path.read_bytes()).decode()
    cap = html.escape(str(path.relative_to(root)))
    return (f'<figure><img alt="{cap}" src="data:image/png;base64,{data}">'
            f"<figcaption>{cap}</figcaption></figure>")


def _run_section(run: Path, anchor: str) -> str:
    cfg_path = run / "config.yaml"
    config = yaml.safe_load(cfg_path.read_text()) or {}
    command = config.get("command", "")
    parts = [f'<h2 id="{anchor}">{html.escape(run.name)} <small>{html.escape(str(command))}</small></h2>',
             f"<p>{html.escape(str(run.resolve()))}</p>"]
    metric_files = sorted(run.rglob("metrics.json"), key=lambda p: (len(p.parts), str(p)))
    for m in metric_files:
        parts.append(_metrics_section(m, run))
    figures = sorted((run / "figures").rglob("*.png")) if (run / "figures").is_dir() else []
    figures += sorted(p for p in run.rglob("figures/*.png") if run / "figures" not in p.parents)
    if figures:
        parts.append("<h3>Figures</h3>" + "".join(figure_html(f, run) for f in figures))
    parts.append("<details><summary>config.yaml</summary><pre>"
                 f"{html.escape(cfg_path.read_text())}</pre></details>")
    return "\n".join(parts)


def build_report(runs: Sequence[str | Path], out: str | Path, title: str = "invisible report",
                 intro_html: str = "") -> Path:
    """Write one self-contained HTML page for ``runs`` (run folders) to ``out``; returns ``out``.

    ``intro_html`` (trusted HTML, e.g. a comparison table) goes between the title and the runs.

    Raises:
        ReportError: a path is not a run folder (no ``config.yaml``), or no runs were given.
    """
    runs = [Path(r) for r in runs]
    if not runs:
        raise ReportError("no run folders given; pass one or more RUN_DIR written by an invisible command")
    for r in runs:
        if not (r / "config.yaml").is_file():
            raise ReportError(f"{r}: not a run folder (no config.yaml); pass a folder an invisible command "
                              "wrote with --out")
    anchors = [f"run{i}" for i in range(len(runs))]
    links = "".join(f'<a href="#{a}">{html.escape(r.name)}</a>' for a, r in zip(anchors, runs, strict=True))
    nav = f"<nav>{links}</nav>"
    body = "\n".join(_run_section(r, a) for r, a in zip(runs, anchors, strict=True))
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>{nav}{intro_html}{body}"
            "</body></html>")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(out, page)
