"""Command configurations from files: loading, and the one table of allowed ranges and choices.

Every command that writes a run folder takes ``--config FILE`` (see :mod:`invisible._command`). The file is
YAML or JSON and holds either

- a flat mapping of the command's option names (``batch_size: 8`` or ``batch-size: 8``), optionally with
  ``command: attack single`` (checked), or
- a run folder's own ``config.yaml``: its ``cli`` section (``{command, options}``, written by
  :class:`~invisible.runs.RunFolder` for the command that made the run) is read, so a run can be
  re-run from its folder: ``invisible attack single --config RUN/config.yaml``.

:data:`RULES` is the one place that says which values an option may take (a range or a list of choices
read from the library's own constant); :func:`check_value` applies it to values from the command line and
from files alike, so every invalid value gets one line naming the key and what is allowed.
"""

from __future__ import annotations

import importlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .._checks import InvisibleError


class ConfigFileError(InvisibleError, ValueError):
    """A ``--config`` file is unreadable, names an unknown key or holds an invalid value."""


@dataclass(frozen=True)
class Rule:
    """Allowed values of one option: a numeric range and/or choices.

    ``lo``/``hi`` bound numbers (``None``: unbounded; ``open_lo``/``open_hi`` exclude the bound).
    ``choices`` names a library constant as ``"module:NAME"`` (read lazily, so ``invisible --help`` stays
    fast; a dict constant means its keys). ``each`` splits a comma-separated string and checks every item.
    ``None`` values always pass (an option whose default is ``None`` means "not given").
    """

    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False
    choices: str | None = None
    each: bool = False

    def allowed(self) -> tuple[str, ...]:
        module, name = self.choices.split(":")
        value = getattr(importlib.import_module(module), name)
        return tuple(value)

    def describe(self) -> str:
        """What is allowed, in words: ``>= 1``, ``in (0, 1]`` or ``one of a, b, c``."""
        if self.choices:
            what = "one of " + ", ".join(self.allowed())
            return f"comma-separated, each {what}" if self.each else what
        if self.lo is not None and self.hi is not None:
            return f"in {'(' if self.open_lo else '['}{self.lo:g}, {self.hi:g}{')' if self.open_hi else ']'}"
        if self.lo is not None:
            return f"{'>' if self.open_lo else '>='} {self.lo:g}"
        return f"{'<' if self.open_hi else '<='} {self.hi:g}"

    def ok(self, value: Any) -> bool:
        if value is None:
            return True
        if self.choices:
            items = [v.strip() for v in str(value).split(",")] if self.each else [value]
            allowed = self.allowed()
            return all(v in allowed for v in items)
        if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
            return False
        if self.lo is not None and (value <= self.lo if self.open_lo else value < self.lo):
            return False
        return not (self.hi is not None and (value >= self.hi if self.open_hi else value > self.hi))


def at_least(lo: float) -> Rule:
    return Rule(lo=lo)


def above(lo: float) -> Rule:
    return Rule(lo=lo, open_lo=True)


def between(lo: float, hi: float, open_lo: bool = False, open_hi: bool = False) -> Rule:
    return Rule(lo=lo, hi=hi, open_lo=open_lo, open_hi=open_hi)


def one_of(constant: str, each: bool = False) -> Rule:
    return Rule(choices=constant, each=each)


_NOISE = ("attack single", "attack masked", "attack universal", "attack invisible")

RULES: dict[str, Rule | dict[str, Rule]] = {
    # counts and sizes
    "count": at_least(1), "samples": at_least(1), "frames": at_least(1), "cycle_frames": at_least(2),
    "views": at_least(1), "scenes": at_least(1), "subjects": at_least(1), "batch_size": at_least(1),
    "epochs": at_least(1), "steps": at_least(0), "checkpoint_every": at_least(0), "spp": at_least(1),
    "processes": at_least(1), "substeps": at_least(1), "iterations": at_least(1),
    "texture_size": {"attack tshirt": at_least(1)},  # texels per side; the poster's is a HxW string
    "max_images": at_least(1), "max_train": at_least(1), "max_test": at_least(1), "max_pixels": at_least(1),
    "backgrounds": {"attack geometry": at_least(0)}, "person": between(0, 9), "shards": at_least(1),
    "heldout_azimuths": at_least(0), "heldout_scenes": at_least(0),
    # step sizes, radii, weights
    "lr": above(0), "step_size": above(0), "radius": above(0), "target_radius": above(0),
    "distance": above(0), "eps": at_least(0), "tv": at_least(0), "nps": at_least(0), "l1": at_least(0),
    "max_mm": above(0), "jitter_angle": at_least(0), "jitter_shift": at_least(0),
    "eot_brightness": at_least(0), "eot_contrast": between(0, 1, open_hi=True), "eot_noise": at_least(0),
    "light_jitter": between(0, 1, open_hi=True), "colour_jitter": between(0, 1, open_hi=True),
    "yaw": between(0, 180), "random_fraction": between(0, 1), "test_fraction": between(0, 1, True, True),
    "quantile": between(0, 1, True, True), "target": between(0, 1, open_lo=True), "alpha": above(0),
    # choices, read from the library's constants
    "model": one_of("invisible.models:MODELS"),
    "settings": one_of("invisible.pose.settings:PRESETS"),
    "optimizer": one_of("invisible.attacks.loop:OPTIMIZERS"),
    "norm": one_of("invisible.attacks.noise:NORMS"),
    "part": one_of("invisible.attacks.losses:PARTS"),
    "background": one_of("invisible.attacks.losses:BACKGROUNDS"),
    "edges": one_of("invisible.viz.attribution:EDGES"),
    "interp": one_of("invisible.attacks.poster:INTERPOLATIONS"),
    "skip": one_of("invisible.attribution.vertex_saliency:SKIP_RULES"),
    "body": one_of("invisible.experiments.explain3d_runs:BODIES"),
    "motion": one_of("invisible.bodies.motion:GAIT_NAMES"),
    "garments": one_of("invisible.attacks.tshirt:GARMENT_SETS"),
    "estimator": one_of("invisible.estimators:ESTIMATORS"),
    "variant": one_of("invisible.data.poster_scenes:VARIANTS"),
    "variants": one_of("invisible.data.poster_scenes:VARIANTS", each=True),
    "loss": {
        **{c: one_of("invisible.attacks.losses:LOSSES") for c in _NOISE},
        "attack poster": one_of("invisible.attacks.poster:POSTER_LOSSES"),
        "attack tshirt": one_of("invisible.attacks.tshirt:TSHIRT_LOSSES", each=True),
    },
}
"""Allowed values by option name; a dict value gives the rule per command (options of the same name mean
the same thing across commands, except where a command is named)."""


def rule_for(command: str, name: str) -> Rule | None:
    """The :data:`RULES` entry of option ``name`` in ``command`` ("attack single"), or None."""
    rule = RULES.get(name)
    if isinstance(rule, dict):
        return rule.get(command)
    return rule


def check_value(command: str, name: str, value: Any, where: str) -> None:
    """Raise :class:`ConfigFileError` (one line: ``where``, what is allowed, what came) if ``value`` breaks
    the option's rule. ``where`` names the source, e.g. ``"--batch-size"`` or ``"run.yaml: key 'lr'"``."""
    rule = rule_for(command, name)
    if rule is None:
        return
    values = value if isinstance(value, list | tuple) else [value]
    if rule.each:  # a comma-separated list: name the item that is wrong
        values = [item.strip() for v in values if v is not None for item in str(v).split(",")]
    for v in values:
        if not rule.ok(v):
            raise ConfigFileError(f"{where}: must be {rule.describe()}, got {v!r}")


def load_config_file(path: str | Path, command: str) -> tuple[dict[str, Any], Path]:
    """Read ``path`` (YAML or JSON) into ``{option_name: value}`` for ``command``.

    A run folder may be given instead of its ``config.yaml``. Dashes in keys become underscores. The keys are
    not checked against the command's options here (the caller knows them).

    Returns:
        (values, the file read).
    Raises:
        ConfigFileError: missing or unreadable file, not a mapping, or written for another command.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "config.yaml"
    if not path.is_file():
        raise ConfigFileError(f"{path}: no such config file (give a YAML/JSON file or a run folder)")
    text = path.read_text(encoding="utf-8")
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise ConfigFileError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'YAML'} "
                              f"({first})") from None
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigFileError(f"{path}: expected a mapping of option names to values, got "
                              f"{type(data).__name__}")
    if "cli" in data:  # a run folder's config.yaml: the options of the command that wrote it
        cli = data["cli"]
        if not isinstance(cli, Mapping) or not isinstance(cli.get("options"), Mapping):
            raise ConfigFileError(f"{path}: key 'cli' must hold 'command' and 'options'")
        written_by, values = cli.get("command"), dict(cli["options"])
    else:
        written_by, values = data.get("command"), {k: v for k, v in data.items() if k != "command"}
    if written_by is not None and written_by != command:
        raise ConfigFileError(f"{path}: written for 'invisible {written_by}', not 'invisible {command}'; "
                              f"use that command (or drop the file's 'command' key)")
    return {str(k).replace("-", "_"): v for k, v in values.items()}, path


__all__ = ["RULES", "ConfigFileError", "Rule", "above", "at_least", "between", "check_value",
           "load_config_file", "one_of", "rule_for"]
