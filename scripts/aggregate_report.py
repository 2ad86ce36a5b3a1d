"""Aggregate the runs of an experiments file into tables: mean ± std per scene and variant.

Writes into the experiment's folder: aggregate.csv (every numeric metric and stage time, long
form), aggregate.md (the headline tables: object sizes against the truth as the seed's Table 2,
runtimes per stage, quality metrics), aggregate.html (the same with bar charts, self-contained).

Usage: .venv/bin/python scripts/aggregate_report.py configs/experiments/objects.yaml
"""

from __future__ import annotations

import argparse
import csv
import html
import io
import re
import sys
from typing import Any

import numpy as np

from fusion.atomic import write_text_atomic
from fusion.errors import FusionError
from fusion.experiments import aggregate, collect_runs, load_or_fail


def _pm(stats: dict[str, Any], key: str, fmt: str = ".4g") -> str:
    s = stats.get(key)
    return "–" if s is None else f"{s['mean']:{fmt}} ± {s['std']:{fmt}}"


def tables(agg: list[dict[str, Any]]) -> list[tuple[str, list[str], list[list[str]]]]:
    """Headline tables (title, header, rows) of the aggregate."""
    out = []
    size_rows = []
    for g in agg:
        st = g["stats"]
        for key in sorted(k for k in st if re.search(r"\.(length|width|height)_m$", k)):
            obj = key.rsplit(".", 1)[0]
            dim = key.rsplit(".", 1)[1][: -len("_m")]
            true = st.get(f"{obj}.{dim}_true_m")
            size_rows.append(
                [
                    g["scene"],
                    g["variant"],
                    obj.split(".", 1)[-1],
                    dim,
                    f"{true['mean'] * 100:.1f}" if true else "–",
                    _pm({"v": {k: v * 100 for k, v in st[key].items() if k != "n"}}, "v", ".1f"),
                    _pm(st, f"{obj}.{dim}_pct_diff", ".2f"),
                    str(st[key]["n"]),
                ]
            )
    if size_rows:
        out.append(
            (
                "Object sizes against the truth (cf. the seed's Table 2)",
                [
                    "scene",
                    "variant",
                    "object",
                    "dimension",
                    "true (cm)",
                    "measured (cm)",
                    "difference (%)",
                    "runs",
                ],
                size_rows,
            )
        )
    time_keys = sorted({k for g in agg for k in g["stats"] if k.endswith(".wall_s")})
    out.append(
        (
            "Runtime per stage, seconds (cf. the seed's Tables 4 and 8)",
            ["scene", "variant", *[k[: -len(".wall_s")] for k in time_keys]],
            [
                [g["scene"], g["variant"], *[_pm(g["stats"], k, ".2f") for k in time_keys]]
                for g in agg
            ],
        )
    )
    quality = [
        k
        for k in (
            "metrics.knn_mean",
            "metrics.knn_std",
            "metrics.fscore",
            "align.yaw_deg",
            "align.confidence",
        )
        if any(k in g["stats"] for g in agg)
    ]
    if quality:
        out.append(
            (
                "Quality metrics (cf. the seed's Table 10)",
                ["scene", "variant", *quality],
                [[g["scene"], g["variant"], *[_pm(g["stats"], k) for k in quality]] for g in agg],
            )
        )
    return out


SEED_TABLE2_PCT = (1.60, 4.80, 0.20, 1.18, 13.78, 12.60, 2.00)
"""The seed study's object-size errors on its hybrid clouds (its Table 2), percent."""

RIGHT = {"rotation_deg": 0.5, "scale_rel": 0.005, "translation_m": 0.02}
"""A registration counts as right within these errors against the truth (else it is a wrong
result; a refused one is a failure, never a success)."""


def registration_outcomes(out: Any) -> list[dict[str, Any]]:
    """One row per run under ``out`` (complete or failed): its registration's outcome against
    the truth: ``right``, ``wrong`` (accepted outside :data:`RIGHT`), ``refused`` (the
    register stage failed) or ``failed`` (another stage failed, or the run is unfinished)."""
    import json

    rows = []
    for manifest in sorted(out.glob("*/*/rep*/manifest.json")):
        data = json.loads(manifest.read_text())
        rep = manifest.parent
        row: dict[str, Any] = {"scene": rep.parent.parent.name, "run": rep.name}
        reg = (data.get("metrics") or {}).get("metrics") or {}
        if data.get("status") == "failed":
            row["outcome"] = "refused" if data.get("failed_stage") == "register" else "failed"
            row["error"] = str(data.get("error", ""))[:200]
        elif "registration_rotation_deg" in reg:
            err = {
                "rotation_deg": reg["registration_rotation_deg"],
                "scale_rel": reg["registration_scale_rel"],
                "translation_m": reg["registration_translation_m"],
            }
            row.update(err)
            ok = all(err[k] <= v for k, v in RIGHT.items())
            row["outcome"] = "right" if ok else "wrong"
        elif data.get("status") == "complete":
            continue  # a run without a registration (a LiDAR-only experiment)
        else:
            row["outcome"] = "unfinished"
        rows.append(row)
    return rows


def registration_table(rows: list[dict[str, Any]]) -> tuple[str, list[str], list[list[str]]]:
    """Per scene and in all: runs, right, refused, wrong accepted, other failures, and the
    errors of the right ones (max)."""
    out = []
    for scene in sorted({r["scene"] for r in rows}) + ["all"]:
        rs = [r for r in rows if scene in ("all", r["scene"])]
        right = [r for r in rs if r["outcome"] == "right"]
        count = {o: sum(r["outcome"] == o for r in rs) for o in ("refused", "wrong", "failed")}
        count["failed"] += sum(r["outcome"] == "unfinished" for r in rs)
        worst = (
            f"{max(r['rotation_deg'] for r in right):.3f}° / "
            f"{100 * max(r['scale_rel'] for r in right):.3f} % / "
            f"{1000 * max(r['translation_m'] for r in right):.1f} mm"
            if right
            else "–"
        )
        out.append(
            [
                scene,
                str(len(rs)),
                f"{len(right)} ({100 * len(right) / max(len(rs), 1):.0f} %)",
                str(count["refused"]),
                str(count["wrong"]),
                str(count["failed"]),
                worst,
            ]
        )
    header = ["scene", "runs", "right", "refused", "wrong accepted", "other failures or unfinished"]
    header.append("largest error of the right ones (rotation / scale / translation)")
    limits = ", ".join(f"{k} ≤ {v:g}" for k, v in RIGHT.items())
    return (f"Registration against the truth (right: {limits})", header, out)


def size_summary(rows: list[dict[str, Any]]) -> tuple[str, list[str], list[list[str]]]:
    """Mean and largest absolute size error per scene and in all, over every size of every
    run (a mean over the runs first would let errors of opposite signs cancel), beside the
    seed's Table 2."""
    by_scene: dict[str, list[float]] = {}
    for r in rows:
        errs = [
            abs(v)
            for k, v in r["values"].items()
            if k.endswith("_pct_diff") and not k.startswith("metrics.")
        ]
        by_scene.setdefault(r["scene"], []).extend(errs)
    out = [
        [scene, f"{np.mean(errs):.2f}", f"{max(errs):.2f}", str(len(errs))]
        for scene, errs in sorted(by_scene.items())
        if errs
    ]
    every = [e for errs in by_scene.values() for e in errs]
    if every:
        out.append(["all (fusion)", f"{np.mean(every):.2f}", f"{max(every):.2f}", str(len(every))])
    seed = SEED_TABLE2_PCT
    out.append(
        [
            "seed study, Table 2 (" + ", ".join(f"{v:.2f}" for v in seed) + ")",
            f"{np.mean(seed):.2f}",
            f"{max(seed):.2f}",
            str(len(seed)),
        ]
    )
    header = ["scene", "mean |size error| (%)", "largest |size error| (%)", "sizes"]
    return ("Object sizes on the fused cloud: absolute errors, beside the seed's", header, out)


def to_markdown(title: str, tabs: list[tuple[str, list[str], list[list[str]]]]) -> str:
    lines = [f"# {title}", ""]
    for name, header, rows in tabs:
        lines += [f"## {name}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines.append("")
    return "\n".join(lines)


def _chart(agg: list[dict[str, Any]], key: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{g['scene']}\n{g['variant']}" for g in agg if key in g["stats"]]
    means = [g["stats"][key]["mean"] for g in agg if key in g["stats"]]
    stds = [g["stats"][key]["std"] for g in agg if key in g["stats"]]
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(labels)), 3.2))
    ax.bar(range(len(means)), means, yerr=stds, capsize=4, color="#4477aa")
    ax.set_xticks(range(len(labels)), labels, fontsize=8)
    ax.set_title(key)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def to_html(
    title: str, tabs: list[tuple[str, list[str], list[list[str]]]], agg: list[dict[str, Any]]
) -> str:
    from fusion.report.figures import png_data_uri

    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
        "</title><style>body{font-family:sans-serif;max-width:1200px;margin:2em auto}"
        "td,th{border:1px solid #ccc;padding:.2em .5em}table{border-collapse:collapse}"
        "</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for name, header, rows in tabs:
        parts.append(
            f"<h2>{html.escape(name)}</h2><table><tr>"
            + "".join(f"<th>{html.escape(h)}</th>" for h in header)
            + "</tr>"
        )
        parts += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows]
        parts.append("</table>")
    keys = sorted(
        {
            k
            for g in agg
            for k in g["stats"]
            if k.endswith((".wall_s", "_pct_diff")) or k.startswith("metrics.knn")
        }
    )
    for key in keys:
        parts.append(f"<h3>{html.escape(key)}</h3><img src='{png_data_uri(_chart(agg, key))}'>")
    parts.append("</body></html>")
    return "\n".join(parts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("experiments", help="the experiments YAML")
    args = ap.parse_args()
    try:
        out = load_or_fail(args.experiments)
    except FusionError as exc:
        print(f"aggregate_report: error: {exc}", file=sys.stderr)
        return exc.exit_code
    rows = collect_runs(out)
    if not rows:
        print(f"aggregate_report: error: no complete runs under {out}", file=sys.stderr)
        return 1
    agg = aggregate(rows)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["scene", "variant", "metric", "mean", "std", "n"])
    for g in agg:
        for k, s in g["stats"].items():
            w.writerow([g["scene"], g["variant"], k, s["mean"], s["std"], s["n"]])
    write_text_atomic(out / "aggregate.csv", buf.getvalue())
    title = f"Experiment {out.name}: {len(rows)} complete runs"
    outcomes = registration_outcomes(out)
    tabs = [registration_table(outcomes)] if outcomes else []
    tabs += [size_summary(rows), *tables(agg)]
    write_text_atomic(out / "aggregate.md", to_markdown(title, tabs))
    write_text_atomic(out / "aggregate.html", to_html(title, tabs, agg))
    print(to_markdown(title, tabs))
    print(f"wrote {out / 'aggregate.csv'}, {out / 'aggregate.md'}, {out / 'aggregate.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
