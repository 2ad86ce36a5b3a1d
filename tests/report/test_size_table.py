from __future__ import annotations

from fusion.report.accuracy import size_tables


def _row(measured: float, true: float) -> dict[str, float]:
    return {
        "measured": measured,
        "true": true,
        "abs_diff": measured - true,
        "pct_diff": 100 * (measured - true) / true,
    }


def test_size_table_says_how_each_end_was_located() -> None:
    obj = {
        "name": "bench",
        "points": 6000,
        "sizes": [_row(2.0, 2.0), _row(0.449, 0.45), _row(0.45, 0.45)],
        "sides": {
            "length+": "face",
            "length-": "edge",
            "width+": "edge",
            "width-": "face",
            "top": "cap",
        },
    }
    (table,) = size_tables("metrics", "fused.las", {"objects": [obj]})
    assert table.header[-1] == "ends located by"
    assert [r[-1] for r in table.rows] == ["face, edge", "edge, face", "floor, cap"]
    del obj["sides"]  # metrics written before the sides were recorded
    (table,) = size_tables("metrics", "fused.las", {"objects": [obj]})
    assert len(table.header) == 5 and all(len(r) == 5 for r in table.rows)
