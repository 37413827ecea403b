"""Typed configs: every field a real type (pydrake's YAML loader needs them), and
bad scenario files refused with one line naming the field."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest

from drake_prosthesis.cli import main
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.sim.scenarios import ScenarioConfig, load_scenario, scenario_names


def _dataclasses(root: type) -> set[type]:
    found, todo = set(), [root]
    while todo:
        cls = todo.pop()
        if cls in found:
            continue
        found.add(cls)
        for f in dataclasses.fields(cls):
            assert not isinstance(f.type, str), (
                f"{cls.__name__}.{f.name} has a string annotation: remove "
                "`from __future__ import annotations` from its module")
            for t in (f.type, *typing.get_args(f.type)):
                if dataclasses.is_dataclass(t):
                    todo.append(t)
    return found


@pytest.mark.parametrize("root", [ScenarioConfig, ModelParams])
def test_config_dataclasses_have_real_types(root):
    assert len(_dataclasses(root)) >= 3


@pytest.mark.parametrize("name", ["passive", "paper-sim"])
def test_named_scenarios_load_and_validate(name):
    assert name in scenario_names()
    assert load_scenario(name).name == name


@pytest.mark.parametrize("path", sorted((Path(__file__).parent.parent / "configs").glob("*.yaml")),
                         ids=lambda p: p.name)
def test_committed_config_files_load(path):
    config = load_scenario("paper-sim", path, controller="id-clf-qp-fest")
    assert config.prosthesis.rate_hz > 0


@pytest.mark.parametrize("content, message", [
    ("prosthesis: {epsilon: 2.0}\n", "prosthesis.epsilon must lie in (0, 1)"),
    ("prosthesis: {stance: magic}\n", "unknown prosthesis.stance 'magic'"),
    ("prosthesis: {rate_hz: 0}\n", "prosthesis.rate_hz must be positive"),
    ("prosthesis: {estimator_n: 0}\n", "prosthesis.estimator_n must be >= 1"),
    ("human: {kp: fast}\n", "'human.kp' must be a number"),
    ("integrator: {accuracy: -1}\n", "integrator.accuracy must be positive"),
    ("steps: -3\n", "steps must be >= 0"),
    ("initial: {domain: flying}\n", "initial.domain must be 'ps' or 'pns'"),
    ("plant: [1, 2]\n", "'plant' must be a mapping"),
])
def test_bad_scenario_file_is_one_line_exit_2(tmp_path, capsys, content, message):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(content)
    assert main(["simulate", "--scenario", "paper-sim", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
