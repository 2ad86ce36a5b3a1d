from __future__ import annotations

import numpy as np
import pytest

from fusion.align.histogram import accumulate, find_peak, fold_deg, n_bins


def _hist_from_angles(angles_deg: np.ndarray, bin_deg: float = 0.01) -> np.ndarray:
    rad = np.radians(angles_deg)
    normals = np.stack([np.cos(rad), np.sin(rad), np.zeros_like(rad)], axis=1)
    return accumulate(normals, np.ones(len(rad)), bin_deg)


def test_fold_maps_the_four_wall_directions_to_one_angle() -> None:
    a = np.radians(np.array([17.0, 107.0, 197.0, 287.0, -73.0]))
    normals = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    np.testing.assert_allclose(fold_deg(normals), 17.0, atol=1e-9)
    assert n_bins(0.01) == 9000
    with pytest.raises(ValueError):
        n_bins(0.07)


@pytest.mark.parametrize("true_deg", [0.0, 0.004, 12.3456, 44.999, 89.996, 89.9])
def test_peak_is_found_with_sub_bin_precision_across_the_wrap(true_deg: float) -> None:
    rng = np.random.default_rng(3)
    angles = true_deg + rng.normal(0, 0.3, 200_000)
    peak = find_peak(_hist_from_angles(angles), 0.01)
    err = (peak.angle_deg - true_deg + 45) % 90 - 45
    assert abs(err) < 0.005, peak
    assert peak.share > 0.95 and peak.confidence > 0.9


def test_uniform_histogram_has_low_confidence() -> None:
    angles = np.random.default_rng(0).uniform(0, 360, 200_000)
    peak = find_peak(_hist_from_angles(angles), 0.01)
    assert peak.share < 0.05
    assert peak.confidence < 0.05


def test_second_peak_is_reported() -> None:
    rng = np.random.default_rng(1)
    angles = np.r_[10 + rng.normal(0, 0.2, 100_000), 40 + rng.normal(0, 0.2, 70_000)]
    peak = find_peak(_hist_from_angles(angles), 0.01)
    assert abs(peak.angle_deg - 10) < 0.01
    assert abs(peak.second_angle_deg - 40) < 0.3
    assert 0.6 < peak.second_ratio < 0.8
    assert peak.confidence < 0.5 * peak.share


def test_empty_histogram_raises() -> None:
    with pytest.raises(ValueError, match="empty"):
        find_peak(np.zeros(9000), 0.01)
