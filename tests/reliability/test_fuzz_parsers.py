"""Property-based fuzzing (bounded, fast): mutated LAS headers/files and random configs are
either accepted or refused with the right FusionError subclass, never another exception."""

from __future__ import annotations

import tempfile
from pathlib import Path

import yaml
from corpus import valid_las_bytes, valid_las_with_evlr_bytes
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fusion.errors import ConfigError, InputError
from fusion.io.las import iter_las_chunks, las_info, read_xyz_range
from fusion.pipeline import load_plan

_SEEDS = tempfile.TemporaryDirectory(prefix="fusion-fuzz-seeds-")
LAS = valid_las_bytes(Path(_SEEDS.name), "las", n=40)
LAS_EVLR = valid_las_with_evlr_bytes(Path(_SEEDS.name))
SETTINGS = settings(
    max_examples=60, deadline=2000, suppress_health_check=[HealthCheck.too_slow], database=None
)
INTERESTING = [0, 1, 0x7F, 0x80, 0xFF]


def _read_everything(path: Path) -> None:
    info = las_info(path)
    for _ in iter_las_chunks(path, chunk_points=16):
        pass
    if info.point_count:
        read_xyz_range(path, 0, info.point_count)


mutation = st.tuples(st.integers(0, 400), st.sampled_from(INTERESTING) | st.integers(0, 255))


@SETTINGS
@given(
    seed=st.sampled_from([LAS, LAS_EVLR]),
    mutations=st.lists(mutation, min_size=1, max_size=8),
    cut=st.none() | st.integers(0, 2000),
)
def test_mutated_las_is_read_or_refused_with_input_error(
    seed: bytes, mutations: list[tuple[int, int]], cut: int | None
) -> None:
    data = bytearray(seed)
    for pos, value in mutations:
        if pos < len(data):
            data[pos] = value
    if cut is not None:
        data = data[:cut]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.las"
        path.write_bytes(bytes(data))
        try:
            _read_everything(path)
        except InputError as exc:
            assert str(path) in str(exc)


_KEYS = ["name", "seed", "executor", "stages", "type", "workers", "inputs", "retries", "scene"]
_KEYS += ["synth", "align_axes", "metrics", "lidar", "cloud", "k", "address", "wrokers"]
_scalars = st.none() | st.booleans() | st.integers(-3, 10) | st.floats(allow_nan=True)
_scalars |= st.sampled_from(["local", "dask", "scene.lidar", "synth", "x", "", "../up"])
_values = st.recursive(
    _scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.sampled_from(_KEYS), inner),
    max_leaves=12,
)


@SETTINGS
@given(config=st.dictionaries(st.sampled_from(_KEYS), _values, max_size=5))
def test_random_configs_are_valid_or_refused_with_config_error(config: dict) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "cfg.yaml"
        path.write_text(yaml.safe_dump(config))
        try:
            load_plan(path)
        except ConfigError as exc:
            assert "cfg.yaml" in str(exc)


@SETTINGS
@given(text=st.text(alphabet=st.sampled_from(list("stages:{}[]- \n\t!&*#'\"ab1.,|>")), max_size=80))
def test_yaml_ish_text_is_valid_or_refused_with_config_error(text: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "cfg.yaml"
        path.write_text(text)
        try:
            load_plan(path)
        except ConfigError as exc:
            assert "cfg.yaml" in str(exc)
