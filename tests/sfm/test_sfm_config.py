"""The frames and sfm stages: documented options, unknown keys refused, defaults."""

from __future__ import annotations

from pathlib import Path

import pytest

from fusion.errors import ConfigError
from fusion.pipeline import load_stage_types, plan_run
from fusion.sfm import SfmOptions
from fusion.sfm.images import ImageInfo
from fusion.sfm.reconstruct import feature_image_size


@pytest.mark.parametrize("name", ["frames", "sfm"])
def test_every_option_is_documented(name: str) -> None:
    cls = load_stage_types()[name]
    for field_name, field in cls.Config.model_fields.items():
        if field_name in ("type", "inputs"):
            continue
        assert field.description and len(field.description) > 20, field_name


def test_unknown_key_is_refused_with_a_suggestion(tmp_path: Path) -> None:
    config = {"stages": {"sfm": {"matchin": "exhaustive", "inputs": {"photos": str(tmp_path)}}}}
    with pytest.raises(ConfigError, match="did you mean 'matching'"):
        plan_run(config)


def test_feature_size_follows_downscale_with_a_floor() -> None:
    def info(w: int, h: int) -> list[ImageInfo]:
        return [ImageInfo("a.jpg", w, h)]

    assert feature_image_size(info(3072, 2048), SfmOptions()) == 768  # 4× reduction
    assert feature_image_size(info(1920, 1080), SfmOptions()) == 640  # never below 640
    assert feature_image_size(info(400, 300), SfmOptions()) == 400  # never upsampled
    assert feature_image_size(info(3072, 2048), SfmOptions(max_image_size=500)) == 500
    assert ImageInfo("a.jpg", 4000, 3000, focal_35mm=27).focal_px == pytest.approx(3000)
