"""The report's accuracy sections: the registration (errors against the truth where known,
its σ where the registration estimated them, the transforms found), object sizes and
cloud-to-cloud distances, with human labels and units."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fusion.report import fmt
from fusion.report.run import RunView
from fusion.types import Sim3

GEOREFERENCED_FRAMES = ("lidar", "aligned")
"""Frame names (as in ``T_<target>_<source>``) whose coordinates are the scan's own, so
shown relative to the local origin; other frames (photo, sfm) are arbitrary."""

FRAME_WORDS = {"lidar": "LiDAR", "aligned": "axis-aligned LiDAR", "photo": "photo cloud"}


@dataclass
class Table:
    """A titled table; ``id`` becomes the HTML element id when set."""

    title: str
    header: list[str]
    rows: list[list[str]]
    id: str = ""
    note: str = ""


@dataclass
class Sections:
    """The accuracy tables, in reading order."""

    tables: list[Table] = field(default_factory=list)


def _transform_words(name: str) -> tuple[str, str, str]:
    """(stage, words, target frame) of a manifest transform key ``stage.T_target_source``."""
    stage, _, tname = name.partition(".")
    m = re.fullmatch(r"T_([a-z]+)_([a-z]+)", tname)
    if not m:
        return stage, tname.replace("_", " "), ""
    target, source = m.group(1), m.group(2)
    words = f"{FRAME_WORDS.get(source, source)} → {FRAME_WORDS.get(target, target)}"
    return stage, words, target + "|" + source


def local_translation(T: Sim3, frames: str, origin: np.ndarray | None) -> np.ndarray:
    """T's translation with both georeferenced sides taken relative to ``origin``: for
    x_geo = origin + x_local, a transform between two scan frames becomes
    x'_local = sR x_local + (sR origin + t − origin); one into a scan frame, t − origin."""
    if origin is None:
        return T.t
    target, _, source = frames.partition("|")
    t = T.t - origin if target in GEOREFERENCED_FRAMES else T.t.copy()
    if source in GEOREFERENCED_FRAMES:
        t = t + T.scale * (T.R @ origin)
    return t


def transforms_table(run: RunView, origin: np.ndarray | None) -> Table | None:
    """The transforms found (and the synthetic truth's), in words, local coordinates."""
    rows = []
    for s in run.stages:
        for tname, d in s.transforms.items():
            _, words, frames = _transform_words(f"{s.name}.{tname}")
            T = Sim3.from_dict(d)
            who = "the truth, in the scene's frame" if s.type == "synth" else f"stage {s.name}"
            # A synthetic scene's truth is in the scene's own (local) frame already.
            t = T.t if s.type == "synth" else local_translation(T, frames, origin)
            rows.append(
                [
                    f"{words} ({who})",
                    f"{T.scale:.6f}",
                    fmt.deg(T.rotation_angle_deg()),
                    ", ".join(fmt.metres(v) for v in t),
                ]
            )
    if not rows:
        return None
    where = "relative to the local origin" if origin is not None else "in the scan's frame"
    return Table(
        "Transforms found",
        ["transform", "scale", "rotation", f"translation x, y, z ({where})"],
        rows,
        id="transforms",
    )


def truth_table(stage: str, r: dict[str, Any]) -> Table:
    """A metrics stage's registration errors against the truth."""
    return Table(
        f"Registration against the truth (measured by stage {stage}, "
        f"{r.get('frame', 'LiDAR')} frame)",
        [
            "rotation error",
            "translation error at the object",
            "of the object size",
            "scale error",
            "scale (estimated / true)",
        ],
        [
            [
                fmt.deg(r.get("rotation_deg"), 4),
                fmt.length_m(r.get("translation")),
                fmt.share(r.get("translation_rel"), 2),
                fmt.pct(100 * float(r.get("scale_rel", float("nan"))), 3),
                f"{r.get('scale_est', float('nan')):.6f} / {r.get('scale_true', float('nan')):.6f}",
            ]
        ],
        id="registration-truth",
    )


def _mapping(v: Any) -> dict[str, Any]:
    return v if isinstance(v, dict) else {}


def sigma_table(stage: str, reg: dict[str, Any]) -> Table | None:
    """The registration's standard deviations per axis and its weak directions, if any."""
    sigma = reg.get("sigma")
    if not isinstance(sigma, dict):
        return None
    t = list(sigma.get("translation") or [None] * 3)
    r = list(sigma.get("rotation_deg") or [None] * 3)
    rows = [[a, fmt.length_m(tv), fmt.deg(rv)] for a, tv, rv in zip("xyz", t, r, strict=False)]
    scale = sigma.get("scale_pct")
    note = f"scale σ {fmt.pct(scale, 3)}" if isinstance(scale, (int, float)) else "scale fixed"
    deg = _mapping(reg.get("degeneracy"))
    weak = [str(w.get("words", "")) for w in deg.get("weak_directions") or [] if w.get("words")]
    if deg.get("verdict"):
        note += f"; verdict: {str(deg['verdict']).replace('_', ' ')}"
    if weak:
        note += "; weak: " + "; ".join(weak)
    cov = _mapping(reg.get("covariance"))
    if cov.get("parameterisation"):
        note += f" (covariance of {cov['parameterisation']})"
    return Table(
        f"Registration uncertainty, 1σ (stage {stage})",
        ["axis", "translation σ", "rotation σ"],
        rows,
        id="registration-sigma",
        note=note,
    )


def _located_by(sides: dict[str, str], dim: str) -> str:
    """How the two ends of a dimension were found (the metrics' ``sides``): e.g. "face, edge";
    a height runs from the floor plane."""
    if dim == "height":
        return f"floor, {sides.get('top', '?')}"
    return f"{sides.get(dim + '+', '?')}, {sides.get(dim + '-', '?')}"


def size_tables(stage: str, cloud: str, m: dict[str, Any]) -> list[Table]:
    """One table per measured object: length, width, height against the truth, and (where the
    metrics say) how each dimension's two ends were located."""
    out = []
    for obj in m.get("objects") or []:
        sides = obj.get("sides")
        rows = [
            [
                dim,
                fmt.metres(r["measured"]),
                fmt.metres(r["true"]),
                fmt.length_m(r["abs_diff"], signed=True),
                fmt.pct(r["pct_diff"], 2, signed=True),
                *([_located_by(sides, dim)] if isinstance(sides, dict) else []),
            ]
            for dim, r in zip(("length", "width", "height"), obj["sizes"], strict=True)
        ]
        how = f", {obj['segmented']}" if "segmented" in obj else ""
        header = ["dimension", "measured", "true", "difference", "difference (%)"]
        out.append(
            Table(
                f"Size of the {obj['name']} on {cloud} ({fmt.count(obj.get('points'))} "
                f"points{how}; stage {stage})",
                header + (["ends located by"] if isinstance(sides, dict) else []),
                rows,
            )
        )
    return out


def c2c_table(stage: str, cloud: str, c: dict[str, Any]) -> Table:
    """Cloud-to-cloud distances both ways, and precision / recall / F at τ."""
    labels = {"to_reference": "cloud → reference", "from_reference": "reference → cloud"}
    rows = [
        [labels[d], *(fmt.length_m(c[d].get(k)) for k in ("mean", "median", "rms", "p95", "max"))]
        for d in labels
        if isinstance(c.get(d), dict)
    ]
    return Table(
        f"Cloud-to-cloud distances of {cloud} (stage {stage})",
        ["direction", "mean", "median", "RMS", "95th percentile", "max"],
        rows,
        note=f"at τ = {fmt.length_m(c.get('tau'))}: precision {fmt.ratio(c.get('precision'))}, "
        f"recall {fmt.ratio(c.get('recall'))}, F-score {fmt.ratio(c.get('fscore'))}",
    )


def accuracy_sections(run: RunView, origin: np.ndarray | None) -> Sections:
    """Registration, object sizes and cloud-to-cloud tables of every finished stage."""
    out = Sections()
    for s in run.of_type("metrics"):
        m = s.json("metrics") or {}
        if isinstance(m.get("registration"), dict):
            out.tables.append(truth_table(s.name, m["registration"]))
    for s in run.of_type("register"):
        sig = sigma_table(s.name, s.json("registration") or {})
        if sig is not None:
            out.tables.append(sig)
    tt = transforms_table(run, origin)
    if tt is not None:
        out.tables.append(tt)
    for s in run.of_type("metrics"):
        m = s.json("metrics") or {}
        cloud = str(m.get("cloud", "")).rsplit("/", 1)[-1] or "the cloud"
        out.tables.extend(size_tables(s.name, cloud, m))
        if isinstance(m.get("c2c"), dict):
            out.tables.append(c2c_table(s.name, cloud, m["c2c"]))
    return out
