"""The scan's shadow: photo points under the target's overhangs are left out of the score."""

import numpy as np
from scipy.spatial import cKDTree

from fusion.registration.shadow import seen_share, shadowed


def _grid(x0: float, x1: float, y0: float, y1: float, z: float, step: float = 0.02):
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)])


def _scene():
    """A scanned floor with a hole under a bench seat (0.45 m up) and a second hole in the
    open; the photos saw the whole floor and the seat."""
    floor = _grid(0, 3, 0, 2, 0.0)
    x, y = floor[:, 0], floor[:, 1]
    under_seat = (x > 1.0) & (x < 2.0) & (y > 0.5) & (y < 0.9)
    in_open = (x > 0.2) & (x < 0.6) & (y > 1.4) & (y < 1.8)
    seat = _grid(1.0, 2.0, 0.5, 0.9, 0.45)
    target = np.concatenate([floor[~under_seat & ~in_open], seat])
    source = np.concatenate([floor, seat])
    return target, source, under_seat, in_open


def test_floor_under_a_seat_is_shadowed_a_hole_in_the_open_is_not():
    target, source, under_seat, in_open = _scene()
    tree = cKDTree(target)
    floor = source[: len(under_seat)]
    mask = shadowed(floor, tree, radius=0.04, max_height=1.0)
    inner = under_seat & (floor[:, 0] > 1.1) & (floor[:, 0] < 1.9)
    assert mask[inner].all()
    assert not mask[in_open].any()
    # Too low a reach does not find the seat.
    assert not shadowed(floor[inner], tree, radius=0.04, max_height=0.3).any()


def test_seen_share_leaves_the_shadow_out_only_while_it_is_small():
    target, source, _, _ = _scene()
    tree = cKDTree(target)
    d, _ = tree.query(source, k=1)
    matched = d <= 0.04
    weights = np.ones(len(source))
    fit_all = float(matched.mean())
    fit, shaded = seen_share(weights, matched, source, tree, 0.04, 1.0, max_share=0.5)
    assert 0.0 < shaded < 0.5
    assert fit > fit_all
    # The hole in the open still counts against the fit.
    assert fit < 1.0
    fit_capped, shaded_capped = seen_share(weights, matched, source, tree, 0.04, 1.0, 0.01)
    assert shaded_capped == 0.0
    assert fit_capped == fit_all
