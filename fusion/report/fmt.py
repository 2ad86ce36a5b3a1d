"""Human-readable figures for the report: units attached, digits that match the figure's use."""

from __future__ import annotations

import math
from collections.abc import Callable


def _bad(v: float | None) -> bool:
    return v is None or not math.isfinite(v)


def count(n: float | None) -> str:
    """``1,234,567`` (a count of points, images, voxels)."""
    return "–" if _bad(n) else f"{round(n or 0):,}"


def share(v: float | None, digits: int = 1) -> str:
    """A share 0–1 as a percentage: ``87.5 %``."""
    return "–" if _bad(v) else f"{100 * (v or 0.0):.{digits}f} %"


def pct(v: float | None, digits: int = 2, signed: bool = False) -> str:
    """A value already in per cent: ``0.42 %`` (``+0.42 %`` when signed)."""
    if _bad(v):
        return "–"
    return f"{v:+.{digits}f} %" if signed else f"{v:.{digits}f} %"


def length_m(v: float | None, signed: bool = False) -> str:
    """A length in metres, shown in mm below 1 cm, in cm below 1 m, else in m."""
    if _bad(v):
        return "–"
    x = float(v or 0.0)
    sign = "+" if signed else ""
    a = abs(x)
    if a < 0.01:
        return f"{x * 1000:{sign}.2f} mm"
    if a < 1.0:
        return f"{x * 100:{sign}.2f} cm"
    return f"{x:{sign}.3f} m"


def metres(v: float | None, digits: int = 3) -> str:
    """A length in metres with a fixed number of decimals: ``1.234 m``."""
    return "–" if _bad(v) else f"{v:.{digits}f} m"


def deg(v: float | None, digits: int = 3) -> str:
    """An angle in degrees: ``0.123°``."""
    return "–" if _bad(v) else f"{v:.{digits}f}°"


def ratio(v: float | None, digits: int = 3) -> str:
    """A plain number 0–1 (a confidence, a fitness): ``0.912``."""
    return "–" if _bad(v) else f"{v:.{digits}f}"


def seconds(v: float | None) -> str:
    """A duration: ``0.42 s``, ``12.3 s``, ``4 min 05 s``, ``1 h 02 min``."""
    if _bad(v):
        return "–"
    t = float(v or 0.0)
    if t < 10:
        return f"{t:.2f} s"
    if t < 60:
        return f"{t:.1f} s"
    if t < 3600:
        return f"{int(t // 60)} min {int(t % 60):02d} s"
    return f"{int(t // 3600)} h {int(t % 3600 // 60):02d} min"


def size_bytes(n: int | None) -> str:
    """A file size: ``812 B``, ``3.4 MB``, ``1.20 GB`` (powers of 1000)."""
    if n is None:
        return "–"
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.{2 if unit == 'GB' else 1}f} {unit}"
    return f"{n} B"


def vector(values: list[float], unit_fmt: Callable[[float], str] = length_m) -> str:
    """Three values as ``x 1.2 mm, y 0.8 mm, z 2.1 mm`` with the given formatter."""
    return ", ".join(f"{a} {unit_fmt(v)}" for a, v in zip("xyz", values, strict=False))
