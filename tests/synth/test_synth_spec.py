"""The scene spec: defaults, dict/YAML construction, strictness, validation of sizes."""

from __future__ import annotations

from typing import Any

import pytest
import yaml
from pydantic import BaseModel, ValidationError
from synth_helpers import SMALL

from fusion.synth import SceneSpec


def _models(model: type[BaseModel]) -> list[type[BaseModel]]:
    """``model`` and every model nested in its fields (through lists too)."""
    found: list[type[BaseModel]] = [model]
    for f in model.model_fields.values():
        candidates = [f.annotation, *getattr(f.annotation, "__args__", ())]
        for c in candidates:
            if isinstance(c, type) and issubclass(c, BaseModel) and c not in found:
                found += [m for m in _models(c) if m not in found]
    return found


def test_defaults_are_the_demo_scene() -> None:
    spec = SceneSpec()
    assert spec.target_object == "statue"
    assert spec.objects[spec.target_index].type == "statue"
    assert {o.type for o in spec.objects} == {"bench", "statue", "box"}
    bench = next(o for o in spec.objects if o.type == "bench")
    assert bench.size[0] == 2.0


def test_every_field_has_a_default_and_a_description() -> None:
    models = _models(SceneSpec)
    assert len(models) >= 10  # SceneSpec, Building, Opening, Object, Texture, Lidar, ...
    for model in models:
        assert model.model_config.get("extra") == "forbid", model.__name__
        for name, f in model.model_fields.items():
            assert not f.is_required(), f"{model.__name__}.{name} has no default"
            assert f.description and len(f.description) > 10, f"{model.__name__}.{name}"


def test_from_plain_dict_and_yaml_round_trip() -> None:
    spec = SceneSpec.model_validate(SMALL)
    assert spec.building.yaw_deg == 31.0
    again = SceneSpec.model_validate(yaml.safe_load(yaml.safe_dump(spec.model_dump(mode="json"))))
    assert again == spec


@pytest.mark.parametrize(
    "data",
    [
        {"colour": "red"},
        {"building": {"lenght": 10.0}},
        {"lidar": {"stations": [{"position": [0, 0, 1], "height": 2}]}},
        {"objects": [{"name": "statue", "type": "statue", "material": "gold"}]},
        {"photos": {"fov": 50}},
    ],
)
def test_unknown_keys_are_rejected(data: dict[str, Any]) -> None:
    with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
        SceneSpec.model_validate(data)


@pytest.mark.parametrize(
    "data",
    [
        {"building": {"length": -12.0}},
        {"building": {"wall_thickness": 0.0}},
        {"objects": [{"name": "statue", "type": "statue", "size": [0.8, -0.6, 1.8]}]},
        {"photos": {"width": 0}},
        {"lidar": {"angular_resolution_deg": -0.1}},
        {"lidar": {"range_noise_sigma": -0.01}},
        {"photo_cloud": {"scale_range": [5.0, 0.2]}},
        {"building": {"openings": [{"wall": "east", "width": -1.0}]}},
    ],
)
def test_bad_sizes_are_rejected(data: dict[str, Any]) -> None:
    with pytest.raises(ValidationError):
        SceneSpec.model_validate(data)


def test_scene_consistency_is_checked() -> None:
    with pytest.raises(ValidationError, match="target_object"):
        SceneSpec.model_validate({"target_object": "unicorn"})
    twice = [{"name": "a", "position": [1, 1]}, {"name": "a", "position": [-1, -1]}]
    with pytest.raises(ValidationError, match="unique"):
        SceneSpec.model_validate({"objects": twice, "target_object": "a"})
    with pytest.raises(ValidationError, match="inside the room"):
        SceneSpec.model_validate(
            {"objects": [{"name": "a", "position": [5.9, 0.0]}], "target_object": "a"}
        )
    with pytest.raises(ValidationError, match="beyond the wall"):
        SceneSpec.model_validate({"building": {"openings": [{"wall": "east", "centre": 3.8}]}})


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"lidar": {"stations": [{"position": [6.1, 0.0, 1.5]}]}}, "inside a wall"),
        ({"lidar": {"stations": [{"position": [1.5, -0.5, 1.0]}]}}, "inside object 'statue'"),
        ({"lidar": {"stations": [{"position": [0.0, 0.0, -0.1]}]}}, "inside the ground"),
        ({"lidar": {"stations": [{"position": [0.0, 0.0, 3.1]}]}}, "inside the ceiling"),
        ({"photos": {"ring_heights": [1.0, 3.5]}}, "ring_heights"),
    ],
)
def test_stations_and_cameras_must_be_in_free_space(data: dict[str, Any], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        SceneSpec.model_validate(data)
    # the same station outside the building is fine
    SceneSpec.model_validate({"lidar": {"stations": [{"position": [9.0, 0.0, 1.5]}]}})


def test_non_finite_numbers_are_rejected() -> None:
    with pytest.raises(ValidationError):
        SceneSpec.model_validate({"building": {"length": float("inf")}})
    with pytest.raises(ValidationError):
        SceneSpec.model_validate({"lidar": {"range_noise_sigma": float("nan")}})
