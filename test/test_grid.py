"""Multilinear interpolation on N-d grids."""
import numpy as np
import pytest

from walker_dp_controller.dp.grid import Grid


@pytest.mark.parametrize("ndim", [1, 2, 3])
def test_multilinear_interpolation_is_exact_on_multilinear_functions(ndim):
    rng = np.random.default_rng(ndim)
    axes = [np.sort(rng.uniform(-2, 2, 5 + d)) for d in range(ndim)]
    axes = [np.unique(a) for a in axes]
    g = Grid(axes)
    coef = rng.normal(size=2 ** ndim)

    def f(x):  # sum over subsets S of c_S prod_{d in S} x_d
        out = np.zeros(x.shape[:-1])
        for s in range(2 ** ndim):
            term = np.full(x.shape[:-1], coef[s])
            for d in range(ndim):
                if s >> d & 1:
                    term = term * x[..., d]
            out += term
        return out

    table = f(g.points())
    lo = np.array([a[0] for a in axes])
    hi = np.array([a[-1] for a in axes])
    pts = rng.uniform(lo, hi, size=(200, ndim))
    np.testing.assert_allclose(g.interpolate(table, pts), f(pts), rtol=1e-10, atol=1e-10)


def test_interpolation_hits_grid_values_and_clamps_outside():
    g = Grid.uniform([(0, 3), (-1, 1)], [4, 3])
    table = np.arange(g.size, dtype=float)
    np.testing.assert_allclose(g.interpolate(table, g.points()), table)
    inside = g.interpolate(table, [[3.0, 1.0]])
    np.testing.assert_allclose(g.interpolate(table, [[10.0, 5.0]]), inside)


def test_weights_are_a_convex_combination():
    g = Grid.uniform([(0, 1), (0, 1), (0, 1)], [3, 4, 5])
    idx, w = g.weights(np.random.default_rng(0).uniform(-0.5, 1.5, (100, 3)))
    assert idx.shape == (100, 8) and np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=-1), 1.0)
    assert idx.min() >= 0 and idx.max() < g.size


def test_bad_axes_are_refused():
    with pytest.raises(ValueError):
        Grid([[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError):
        Grid([[1.0]])
