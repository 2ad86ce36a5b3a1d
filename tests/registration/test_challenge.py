"""The challenge step's pieces on small synthetic clouds."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.registration.challenge import bounded_profile, slide_profile
from fusion.registration.prepared import PreparedCloud
from fusion.types import Sim3


def _room(rng: np.random.Generator) -> np.ndarray:
    """A floor, two walls and a box (2 cm sampling, 4 × 3 × 2.5 m), as (N, 3) points."""
    floor = np.column_stack([rng.uniform(0, 4, 30000), rng.uniform(0, 3, 30000), np.zeros(30000)])
    wall_x = np.column_stack(
        [np.zeros(15000), rng.uniform(0, 3, 15000), rng.uniform(0, 2.5, 15000)]
    )
    wall_y = np.column_stack(
        [rng.uniform(0, 4, 15000), np.zeros(15000), rng.uniform(0, 2.5, 15000)]
    )
    box = rng.uniform(0, 1, (6000, 3)) * [0.6, 0.4, 0.8] + [2.0, 1.5, 0.0]
    return np.vstack([floor, wall_x, wall_y, box])


@pytest.mark.parametrize("turn_deg", [0.0, 90.0, 180.0])
def test_bounded_profile_keeps_the_maximum_and_every_value_of_interest(turn_deg: float) -> None:
    """The bounded profile skips lags but finds the whole profile's maximum at the same
    lag, and equals it wherever it is at or above the value of interest."""
    rng = np.random.default_rng(3)
    target = _room(rng)
    pt = PreparedCloud(target, 0.02, 0.04, len(target))
    T = Sim3.from_yaw(np.radians(turn_deg), pivot=(2.0, 1.5, 1.0))
    moved = T.apply(target[rng.choice(len(target), 300, replace=False)]) + [0.13, -0.07, 0.21]
    lags = np.arange(-4.0, 4.0 + 0.04, 0.04)
    reach = 0.08
    zero = int(np.argmin(np.abs(lags)))
    skipped = 0
    for axis in np.eye(3):
        whole = slide_profile(moved, pt, axis, lags, reach)
        peak = bounded_profile(moved, pt, axis, lags, reach, np.max)
        assert int(np.argmax(peak)) == int(np.argmax(whole))
        at_least = 0.6 * whole[zero]
        part = bounded_profile(moved, pt, axis, lags, reach, lambda p: 0.6 * float(p[zero]))
        for prof, least in ((peak, whole.max()), (part, at_least)):
            kept = np.isfinite(prof)
            np.testing.assert_array_equal(prof[kept], whole[kept])
            assert np.all(kept[whole >= least])
            skipped += int((~kept).sum())
    assert skipped > 0  # the bound did leave lags out
