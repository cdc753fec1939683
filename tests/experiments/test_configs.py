"""``--config FILE`` on run-folder commands (invisible._command.run_command): file values, command-line
overrides, one-line errors for unknown keys and invalid values, required options from the file, re-running
a run from its own folder; versions.yaml in every run folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
import yaml
from typer.testing import CliRunner

from invisible._command import run_command
from invisible.experiments.configs import RULES, ConfigFileError, check_value, load_config_file, rule_for
from invisible.runs import RunFolder

app = typer.Typer()


@app.command("toy")
@run_command
def toy(
    image: Path = typer.Argument(..., help="An input file."),
    steps: int = typer.Option(10, help="Steps."),
    lr: float = typer.Option(0.5, help="Step size."),
    optimizer: str = typer.Option("sign", help="sign, adam or sgd."),
    fast: bool = typer.Option(False, help="A flag."),
    sizes: list[int] = typer.Option([], "--size", help="Repeatable."),
    seed: int = typer.Option(0, help="Seed."),
    out: Path = typer.Option(Path("runs/toy"), help="Run folder."),
) -> None:
    """Writes a run folder whose config is the resolved options (as a library command would)."""
    run = RunFolder(out, {"command": "toy", "image": image, "steps": steps, "lr": lr, "optimizer": optimizer,
                          "fast": fast, "sizes": sizes, "seed": seed})
    run.write_json("metrics.json", {"types": [type(v).__name__ for v in (image, steps, lr, fast)]})


@app.command("other")
@run_command
def other(out: Path = typer.Option(Path("runs/other"))) -> None:
    """A second command (so the app is a group and commands have names)."""
    RunFolder(out, {"command": "other"})


def _run(*args: str):
    return CliRunner().invoke(app, list(args))


def _error(result) -> str:
    assert result.exit_code == 2, result.output
    lines = [x for x in result.output.splitlines() if x.strip()]
    assert len(lines) == 1, result.output  # one line
    return lines[0]


def test_file_values_typed_and_the_command_line_wins(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"image": "a.png", "steps": "7", "lr": 2, "fast": "yes", "size": [3, 4],
                                   "optimizer": "adam", "seed": 5}))
    out = tmp_path / "run"
    r = _run("toy", "--config", str(cfg), "--steps", "3", "--out", str(out))
    assert r.exit_code == 0, r.output
    c = yaml.safe_load((out / "config.yaml").read_text())
    assert (c["image"], c["steps"], c["lr"], c["fast"], c["sizes"], c["optimizer"]) == \
        ("a.png", 3, 2.0, True, [3, 4], "adam")
    assert json.loads((out / "metrics.json").read_text())["types"] == ["PosixPath", "int", "float", "bool"]
    # the invocation is recorded; it may change on resume without the run being refused
    assert c["cli"]["command"] == "toy" and c["cli"]["options"]["steps"] == 3
    # versions and seeds of the run
    v = yaml.safe_load((out / "versions.yaml").read_text())
    assert v["packages"]["torch"] and v["python"].startswith("3.") and v["seeds"] == {"seed": 5}
    assert v["threads"]["cpu_count"] >= 1 and "torch" in v["threads"]


def test_rerun_from_a_run_folder_with_an_override(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert _run("toy", "x.png", "--lr", "0.25", "--size", "8", "--out", str(a)).exit_code == 0
    r = _run("toy", "--config", str(a), "--out", str(b), "--seed", "3")
    assert r.exit_code == 0, r.output
    ca, cb = (yaml.safe_load((p / "config.yaml").read_text()) for p in (a, b))
    assert cb["lr"] == 0.25 and cb["sizes"] == [8] and cb["image"] == "x.png" and cb["seed"] == 3
    assert {k: v for k, v in ca.items() if k not in ("cli", "seed")} == \
        {k: v for k, v in cb.items() if k not in ("cli", "seed")}
    # the same folder again from its own config resumes it (same config)
    assert _run("toy", "--config", str(a / "config.yaml")).exit_code == 0
    assert "resumed" in (a / "log.txt").read_text()
    # another command refuses it, naming the command that wrote it
    assert "written for 'invisible toy'" in _error(_run("other", "--config", str(a)))


@pytest.mark.parametrize("content, message", [
    ({"image": "a.png", "stepz": 3}, "unknown key 'stepz' for 'invisible toy'; allowed: fast, image, lr,"),
    ({"image": "a.png", "steps": 1.5}, "key 'steps': expected int, got 1.5"),
    ({"image": "a.png", "steps": -1}, "key 'steps': must be >= 0, got -1"),
    ({"image": "a.png", "lr": 0}, "key 'lr': must be > 0, got 0.0"),
    ({"image": "a.png", "optimizer": "adamw"},
     "key 'optimizer': must be one of sign, adam, sgd, got 'adamw'"),
    ({"image": "a.png", "fast": "maybe"}, "key 'fast': expected bool, got 'maybe'"),
    ({"image": ["a.png", "b.png"]}, "key 'image': expected Path, got ['a.png', 'b.png']"),
    ([1, 2], "expected a mapping of option names to values, got list"),
])
def test_file_errors_are_one_line_naming_the_key(tmp_path, content, message):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(content))
    line = _error(_run("toy", "--config", str(cfg), "--out", str(tmp_path / "run")))
    assert message in line and str(cfg) in line
    assert not (tmp_path / "run").exists()  # nothing was started


def test_command_line_values_get_the_same_checks_and_required_options_come_from_the_file(tmp_path):
    assert _error(_run("toy", "a.png", "--optimizer", "adamw")) == \
        "error: --optimizer: must be one of sign, adam, sgd, got 'adamw'"
    assert _error(_run("toy", "a.png", "--steps", "-2")) == "error: --steps: must be >= 0, got -2"
    assert _error(_run("toy")) == "error: missing IMAGE: give it on the command line or in --config"
    assert "no such config file" in _error(_run("toy", "--config", str(tmp_path / "none.yaml")))
    bad = tmp_path / "bad.json"
    bad.write_text("{steps: 3}")
    assert "not valid JSON" in _error(_run("toy", "--config", str(bad)))
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"command": "toy", "image": "f.png", "batch-size": 1}))
    assert "unknown key 'batch_size'" in _error(_run("toy", "--config", str(good)))


def test_rules_name_the_library_constants():
    from invisible.attacks.loop import OPTIMIZERS
    from invisible.attacks.tshirt import TSHIRT_LOSSES

    assert rule_for("attack single", "optimizer").allowed() == OPTIMIZERS
    assert rule_for("attack tshirt", "loss").allowed() == tuple(TSHIRT_LOSSES)
    assert rule_for("attack geometry", "backgrounds") is not None
    assert rule_for("dataset people", "backgrounds") is None  # a folder there, not a count
    check_value("attack tshirt", "loss", "l2,kl", "--loss")  # comma lists: every item checked
    with pytest.raises(ConfigFileError, match="--loss: must be comma-separated, each one of .*, got 'l3'$"):
        check_value("attack tshirt", "loss", "l2,l3", "--loss")
    with pytest.raises(ConfigFileError, match=r"--quantile: must be in \(0, 1\), got 1.0"):
        check_value("explain", "quantile", 1.0, "--quantile")
    for rule in RULES.values():  # every choices constant resolves
        for r in rule.values() if isinstance(rule, dict) else [rule]:
            if r.choices:
                assert r.allowed()


def test_a_folder_of_many_runs_gets_the_invocation(tmp_path):
    """A command whose --out gets no RunFolder of its own (a study) still records how it was called."""
    sub = typer.Typer()

    @sub.command("study")
    @run_command
    def study(n: int = typer.Option(2), out: Path = typer.Option(...)) -> None:
        for k in range(n):
            RunFolder(out / f"run{k}", {"k": k})

    sub.command("other")(other)
    out = tmp_path / "study"
    assert CliRunner().invoke(sub, ["study", "--out", str(out)]).exit_code == 0
    c = yaml.safe_load((out / "config.yaml").read_text())
    assert c == {"command": "study", "cli": {"command": "study", "options": {"n": 2, "out": str(out)}}}
    assert "cli" not in yaml.safe_load((out / "run0" / "config.yaml").read_text())
    assert (out / "versions.yaml").is_file()
    values, _ = load_config_file(out, "study")
    assert values == {"n": 2, "out": str(out)}
