"""Small real stages used by the pipeline tests (registered when this module is imported)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import ClassVar

from pydantic import Field

from fusion.config import StageConfig, StrictModel
from fusion.pipeline import Stage, StageContext, StageResult, register_stage
from fusion.types import Sim3

CALLS: dict[str, int] = {}


class Step(StrictModel):
    """One step."""

    max_iterations: int = Field(default=10, gt=0)
    """Iterations of the step."""


class WriteConfig(StageConfig):
    """Writes `count` lines."""

    type: str = "write_lines"
    count: int = Field(default=3, gt=0)
    """How many lines to write."""
    voxel_size_m: float = Field(default=0.5, gt=0)
    """A size in metres."""
    steps: list[Step] = Field(default_factory=list)
    """Steps."""
    fail: bool = False
    """Raise half-way (to test that failed stages leave nothing)."""
    wait_for: str | None = None
    """Before writing, wait (at most 60 s) until this file exists (to hold a run in flight)."""


@register_stage
class WriteLines(Stage):
    type_name = "write_lines"
    Config = WriteConfig
    inputs: ClassVar[dict[str, bool]] = {"text": False}
    outputs = ("text",)
    summary = "test stage: writes lines (and appends its input)"

    def run(self, ctx: StageContext) -> StageResult:
        cfg = ctx.config
        assert isinstance(cfg, WriteConfig)
        CALLS[ctx.name] = CALLS.get(ctx.name, 0) + 1
        out = ctx.out_dir / "lines.txt"
        deadline = time.monotonic() + 60
        while cfg.wait_for and not Path(cfg.wait_for).exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        lines = [f"{ctx.name} {i} seed={ctx.seed}" for i in range(cfg.count)]
        if "text" in ctx.inputs:
            lines += ctx.inputs["text"].read_text().splitlines()
        out.write_text("\n".join(lines))
        if cfg.fail:
            raise RuntimeError("asked to fail")
        return StageResult(
            artefacts={"text": out},
            transforms={"T_b_a": Sim3(2.0, [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [1, 2, 3])},
            metrics={"lines": len(lines)},
        )
