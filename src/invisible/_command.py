"""The one wrapper every run-folder command of the CLI goes through (:func:`run_command`).

It adds ``--config FILE`` to the command: a YAML/JSON file of option values, or a run folder (its
``config.yaml`` records the invocation that made it), so a run can be re-run from its folder. Options given
explicitly on the command line override the file (``ctx.get_parameter_source``). Every value from the command
line or the file is checked against :data:`invisible.experiments.configs.RULES`, and unknown keys, invalid
values and every :class:`~invisible._checks.InvisibleError` the command raises end in one line on stderr and
exit status 2. Options that are required become "required here or in --config".

The invocation (command and every resolved option) is recorded in the run folder's ``config.yaml`` under
``cli``; a command whose ``--out`` folder gets no :class:`~invisible.runs.RunFolder` of its own
(a study of many runs, the demo) gets a small ``config.yaml`` + ``versions.yaml`` there instead.
"""

from __future__ import annotations

import copy
import functools
import inspect
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer
from typer.models import ParameterInfo

CONFIG_HELP = ("YAML/JSON file of option values, or a run folder to re-run from its config.yaml; options "
               "given on the command line override it.")
_CTX, _CONFIG = "invisible_ctx_", "invisible_config_"


def fail(message: str) -> None:
    """Print a one-line error and exit with status 2."""
    typer.secho(f"error: {message}", fg="red", err=True)
    raise typer.Exit(code=2)


def _from_command_line(ctx: typer.Context, name: str) -> bool:
    source = ctx.get_parameter_source(name)
    return source is not None and source.name in ("COMMANDLINE", "ENVIRONMENT", "PROMPT")


def _display(param) -> str:
    """``--batch-size`` for an option, ``IMAGES`` for an argument."""
    longs = [o for o in getattr(param, "opts", ()) if o.startswith("--")]
    return longs[0] if longs else param.name.upper()


_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


def _scalar(kind: Any, raw: Any, where: str) -> Any:
    """One file value as the annotation ``kind`` (int, float, bool, str, Path) or a one-line error."""
    from .experiments.configs import ConfigFileError

    bad = ConfigFileError(f"{where}: expected {getattr(kind, '__name__', kind)}, got {raw!r}")
    if isinstance(raw, list | tuple | dict):
        raise bad
    if kind is bool:
        if isinstance(raw, bool):
            return raw
        text = str(raw).strip().lower()
        if text in _TRUE or text in _FALSE:
            return text in _TRUE
        raise bad
    if isinstance(raw, bool) and kind in (int, float):
        raise bad
    if kind is int:
        try:
            value = float(raw) if isinstance(raw, float) else int(str(raw).strip())
        except ValueError:
            raise bad from None
        if isinstance(value, float) and not value.is_integer():
            raise bad
        return int(value)
    if kind is float:
        try:
            return float(raw)
        except ValueError:
            raise bad from None
    if kind is Path:
        return Path(str(raw))
    return str(raw)


def _convert(annotation: Any, raw: Any, where: str) -> Any:
    """A value read from a config file, typed as the command's annotation says (list[X] takes a list)."""
    if raw is None:
        return None
    if typing.get_origin(annotation) is list:
        (item,) = typing.get_args(annotation) or (str,)
        return [_scalar(item, v, f"{where}[{k}]")
                for k, v in enumerate(raw if isinstance(raw, list | tuple) else [raw])]
    return _scalar(annotation, raw, where)


def _merge_config(ctx: typer.Context, command: str, kwargs: dict, path: Path, hints: dict) -> None:
    """Set ``kwargs`` from the file where the option was not given on the command line."""
    from .experiments.configs import ConfigFileError, check_value, load_config_file

    values, path = load_config_file(path, command)
    params = {p.name: p for p in ctx.command.params if p.name in kwargs}
    aliases = {p.name: p.name for p in params.values()}
    for p in params.values():
        aliases.update({o.lstrip("-").replace("-", "_"): p.name for o in p.opts if o.startswith("--")})
    unknown = [k for k in values if k not in aliases]
    if unknown:
        raise ConfigFileError(f"{path}: unknown key {unknown[0]!r} for 'invisible {command}'; allowed: "
                              f"{', '.join(sorted(params))}")
    for key, raw in values.items():
        name = aliases[key]
        if _from_command_line(ctx, name):
            continue
        where = f"{path}: key {key!r}"
        kwargs[name] = _convert(hints.get(name), raw, where)
        check_value(command, name, kwargs[name], where)


def _required_here_or_in_file(sig: inspect.Signature) -> tuple[list[inspect.Parameter], list[str]]:
    """The signature's parameters with required ones made optional (checked after the file is read)."""
    params, required = [], []
    for p in sig.parameters.values():
        info = p.default
        if isinstance(info, ParameterInfo) and info.default is ...:
            info = copy.copy(info)
            info.default = None
            info.help = f"{info.help or ''} Required (here or in --config).".strip()
            p = p.replace(default=info)
            required.append(p.name)
        params.append(p)
    return params, required


def run_command(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Decorate a typer command that writes a run folder (put it under ``@app.command()``); see the module."""
    from .experiments.configs import check_value

    sig = inspect.signature(fn, eval_str=True)
    params, required = _required_here_or_in_file(sig)
    hints = {p.name: p.annotation for p in params}
    params += [inspect.Parameter(_CTX, inspect.Parameter.KEYWORD_ONLY, annotation=typer.Context),
               inspect.Parameter(_CONFIG, inspect.Parameter.KEYWORD_ONLY, annotation=Path,
                                 default=typer.Option(None, "--config", help=CONFIG_HELP))]

    @functools.wraps(fn)
    def wrapper(**kwargs: Any) -> Any:
        from ._checks import InvisibleError
        from .runs import cli_invocation

        ctx, config_path = kwargs.pop(_CTX), kwargs.pop(_CONFIG)
        command = " ".join(ctx.command_path.split()[1:])
        by_name = {p.name: p for p in ctx.command.params}
        try:
            for name, value in kwargs.items():
                if _from_command_line(ctx, name):
                    check_value(command, name, value, _display(by_name[name]))
            if config_path is not None:
                _merge_config(ctx, command, kwargs, config_path, hints)
            missing = [n for n in required if kwargs.get(n) in (None, [], ())]
            if missing:
                fail(f"missing {_display(by_name[missing[0]])}: give it on the command line or in --config")
            out = kwargs.get("out")
            with cli_invocation(command, kwargs, out) as record:
                result = fn(**kwargs)
            if not record["claimed"] and out is not None and Path(out).is_dir():
                _write_invocation(Path(out), record)
        except (InvisibleError, FileNotFoundError) as exc:
            fail(str(exc))
        return result

    wrapper.__signature__ = sig.replace(parameters=params)  # type: ignore[attr-defined]
    wrapper.__annotations__ = {p.name: p.annotation for p in params}
    return wrapper


def _write_invocation(out: Path, record: dict) -> None:
    """``out/config.yaml`` (``command`` + ``cli``) and ``versions.yaml`` for a command whose folder holds
    many runs (no RunFolder of its own); an existing run's config.yaml is never replaced."""
    import yaml

    from .runs import CLI_KEY, atomic_write_text, write_versions

    path = out / "config.yaml"
    if path.is_file():
        old = yaml.safe_load(path.read_text()) or {}
        if not isinstance(old, dict) or set(old) - {"command", CLI_KEY}:
            return
    invocation = {"command": record["command"], "options": record["options"]}
    cfg = {"command": record["command"], CLI_KEY: invocation}
    atomic_write_text(path, yaml.safe_dump(cfg, sort_keys=False))
    write_versions(out, record["options"])


__all__ = ["CONFIG_HELP", "fail", "run_command"]
