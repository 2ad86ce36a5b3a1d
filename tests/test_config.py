from __future__ import annotations

from pathlib import Path

import pipeline_stages  # noqa: F401  registers the test stage
import pytest

from fusion.config import apply_override, format_key_path, load_yaml, parse_key_path
from fusion.errors import ConfigError
from fusion.pipeline import load_plan, plan_run


def _write(tmp_path: Path, text: str, name: str = "demo.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_key_path_round_trip() -> None:
    parts = parse_key_path("stages.register.fine[0].max_iterations")
    assert parts == ["stages", "register", "fine", 0, "max_iterations"]
    assert format_key_path(parts) == "stages.register.fine[0].max_iterations"
    with pytest.raises(ConfigError):
        parse_key_path("a..b")


def test_defaults_are_filled_in(tmp_path: Path) -> None:
    plan = load_plan(_write(tmp_path, "name: x\nstages:\n  a: {type: write_lines}\n"))
    resolved = plan.resolved()
    assert resolved["stages"]["a"]["count"] == 3
    assert resolved["executor"]["type"] == "local"
    assert resolved["name"] == "x"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "stages:\n  a: {type: write_lines, cuont: 3}\n",
            "demo.yaml: stages.a.cuont: unknown key 'cuont'; did you mean 'count'?",
        ),
        (
            "stages:\n  a: {type: write_lines, count: many}\n",
            "demo.yaml: stages.a.count: expected an integer, got 'many'",
        ),
        (
            "stages:\n  a: {type: write_lines, count: -3}\n",
            "demo.yaml: stages.a.count: expected a positive integer, got -3",
        ),
        (
            "stages:\n  a: {type: write_lines, voxel_size_m: -0.1}\n",
            "demo.yaml: stages.a.voxel_size_m: expected a positive number, got -0.1",
        ),
        (
            "stages:\n  a: {type: write_lines, steps: [{max_iterations: -3}]}\n",
            "demo.yaml: stages.a.steps[0].max_iterations: expected a positive integer, got -3",
        ),
        (
            "stages:\n  a: {type: write_lines, steps: [{max_iteratoins: 3}]}\n",
            "demo.yaml: stages.a.steps[0].max_iteratoins: unknown key 'max_iteratoins'; did you "
            "mean 'max_iterations'?",
        ),
        (
            "stages:\n  a: {type: write_line}\n",
            "demo.yaml: stages.a.type: unknown stage type 'write_line'; "
            "did you mean 'write_lines'?",
        ),
        ("seeed: 3\n", "demo.yaml: seeed: unknown key 'seeed'; did you mean 'seed'?"),
        ("executor: {type: spark}\n", "demo.yaml: executor.type: expected 'local' or 'dask'"),
        (
            "stages:\n  a: {type: write_lines, inputs: {text: b.text}}\n  b: {type: write_lines}\n",
            "demo.yaml: stages.a.inputs.text: 'b.text' is neither an earlier stage's output",
        ),
        (
            "stages:\n  a: {type: write_lines, inputs: {txt: x}}\n",
            "demo.yaml: stages.a.inputs.txt: stage type 'write_lines' has no input 'txt'; did you "
            "mean 'text'?",
        ),
        (
            "stages:\n  a: {type: write_lines, inputs: {text: a.text}}\n",
            "demo.yaml: stages.a.inputs.text: a stage cannot take its own output",
        ),
        ("stages: [a, b]\n", "demo.yaml: stages: expected a mapping"),
        ("stages:\n  a: 3\n", "demo.yaml: stages.a: expected a mapping of stage options"),
        ("a: [\n", "demo.yaml: invalid YAML at line"),
        ("- 1\n", "demo.yaml: expected a mapping at the top level"),
    ],
)
def test_config_errors_name_file_and_key(tmp_path: Path, text: str, expected: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_plan(_write(tmp_path, text))
    message = str(err.value)
    assert message.startswith(expected), message
    assert "\n" not in message


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nope.yaml: file does not exist"):
        load_yaml(tmp_path / "nope.yaml")


def test_yaml_is_loaded_safely(tmp_path: Path) -> None:
    path = _write(tmp_path, "name: !!python/object/apply:os.system ['echo hacked']\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_yaml(path)


def test_overrides(tmp_path: Path) -> None:
    path = _write(tmp_path, "stages:\n  a: {type: write_lines, steps: [{max_iterations: 4}]}\n")
    plan = load_plan(
        path,
        [
            "a.count=7",
            "stages.a.steps[0].max_iterations=9",
            "seed=5",
            "a.steps[1].max_iterations=2",
        ],
    )
    cfg = plan.stages[0].config
    assert cfg.count == 7  # type: ignore[attr-defined]
    assert [s.max_iterations for s in cfg.steps] == [9, 2]  # type: ignore[attr-defined]
    assert plan.config.seed == 5
    with pytest.raises(ConfigError, match="stages.a.count: expected a positive integer, got -1"):
        load_plan(path, ["a.count=-1"])
    with pytest.raises(ConfigError, match="key=value"):
        load_plan(path, ["a.count"])


def test_apply_override_creates_nested_keys() -> None:
    data: dict = {}
    apply_override(data, "executor.workers=3")
    assert data == {"executor": {"workers": 3}}


def test_default_input_binding_takes_latest_producer(tmp_path: Path) -> None:
    plan = plan_run(
        {
            "stages": {
                "a": {"type": "write_lines"},
                "b": {"type": "write_lines"},
                "c": {"type": "write_lines"},
            }
        }
    )
    assert "text" not in plan.stages[0].bindings
    assert plan.stages[2].bindings["text"].describe() == "b.text"
    (tmp_path / "in.txt").write_text("hello")
    plan = plan_run(
        {"stages": {"a": {"type": "write_lines", "inputs": {"text": "in.txt"}}}},
        source=tmp_path / "x.yaml",
    )
    assert plan.stages[0].bindings["text"].path == (tmp_path / "in.txt").resolve()
