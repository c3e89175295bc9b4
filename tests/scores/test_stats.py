"""The aggregate statistics against rliable's definitions on fixed data."""

import numpy as np
import pytest

from scores import stats

RNG = np.random.default_rng(7)
# Fixed data: 12 runs x 3 tasks of scores in [0, 100], with ties (rounded), as rliable's
# (num_runs, num_tasks) matrices.
X = np.round(RNG.uniform(20, 100, size=(12, 3)), 0)
Y = np.round(RNG.uniform(10, 90, size=(12, 3)), 0)


def _cols(m):
    return [m[:, k] for k in range(m.shape[1])]


def test_iqm_matches_rliable():
    rm = pytest.importorskip("rliable.metrics")
    assert stats.iqm(X) == pytest.approx(rm.aggregate_iqm(X), abs=1e-12)
    assert stats.iqm(np.concatenate(_cols(X))) == pytest.approx(rm.aggregate_iqm(X), abs=1e-12)


def test_probability_of_improvement_matches_rliable():
    rm = pytest.importorskip("rliable.metrics")
    assert stats.probability_of_improvement(_cols(X), _cols(Y)) == pytest.approx(
        rm.probability_of_improvement(X, Y), abs=1e-12
    )
    assert stats.probability_of_improvement(_cols(X), _cols(X)) == 0.5
    assert stats.probability_of_improvement(_cols(X + 200), _cols(X)) == 1.0


def _rliable_interval_estimates(fn, *arrays, reps):
    """rliable's ``get_interval_estimates`` (percentile, 95 %): its own code where
    ``rliable.library`` imports, else its published method written out: each resample
    draws ``np.random.choice(num_runs, (num_runs, num_tasks))`` run indices per task column
    (``StratifiedBootstrap.update_indices``), independently per array
    (``StratifiedIndependentBootstrap``), and the interval is the 2.5 and 97.5
    percentiles of the statistic."""
    try:
        import rliable.library as lib

        _, cis = lib.get_interval_estimates(
            {"a": arrays if len(arrays) > 1 else arrays[0]}, lambda *a: np.array([fn(*a)]), reps=reps
        )
        return float(cis["a"][0, 0]), float(cis["a"][1, 0])
    except Exception:  # rliable.library needs arch < 8, which fails to import under pandas 3
        pass
    values = []
    for _ in range(reps):
        res = []
        for a in arrays:
            idx = np.random.choice(a.shape[0], a.shape, replace=True)
            res.append(a[idx, np.arange(a.shape[1])[None, :]])
        values.append(fn(*res))
    lo, hi = np.percentile(values, [2.5, 97.5])
    return float(lo), float(hi)


def test_interval_estimates_match_rliables_stratified_bootstrap():
    """rliable's stratified-bootstrap percentile intervals and ours agree to within the
    Monte-Carlo error of the resample counts."""
    rm = pytest.importorskip("rliable.metrics")
    np.random.seed(0)  # rliable draws its indices from numpy's global generator
    lo_r, hi_r = _rliable_interval_estimates(rm.aggregate_iqm, X, reps=5000)
    _, lo, hi = stats.iqm_ci(_cols(X), reps=20000, seed=1)
    assert lo == pytest.approx(lo_r, abs=1.2) and hi == pytest.approx(hi_r, abs=1.2)
    np.random.seed(0)
    plo_r, phi_r = _rliable_interval_estimates(rm.probability_of_improvement, X, Y, reps=600)
    _, plo, phi = stats.probability_of_improvement_ci(_cols(X), _cols(Y), reps=3000, seed=1)
    assert plo == pytest.approx(plo_r, abs=0.04) and phi == pytest.approx(phi_r, abs=0.04)
    # Not a tautology: an unstratified bootstrap (pooling the tasks) gives another interval.
    pooled = X.ravel()
    rng = np.random.default_rng(1)
    boot = [stats.iqm(pooled[rng.integers(0, pooled.size, pooled.size)]) for _ in range(4000)]
    assert abs(np.percentile(boot, 2.5) - lo) + abs(np.percentile(boot, 97.5) - hi) > 0.3


def test_bootstrap_is_seeded_and_stratified():
    a = stats.iqm_ci(_cols(X), reps=1000, seed=3)
    assert a == stats.iqm_ci(_cols(X), reps=1000, seed=3)
    assert a != stats.iqm_ci(_cols(X), reps=1000, seed=4)
    point, lo, hi = a
    assert lo <= point <= hi
    # Stratified: each task keeps its own episodes in every resample, so tasks that are
    # constant within themselves give a degenerate interval (an unstratified bootstrap
    # over the pooled scores would not).
    const = [np.full(8, 10.0), np.full(8, 50.0), np.full(8, 90.0)]
    assert stats.iqm_ci(const, reps=500, seed=0) == (50.0, 50.0, 50.0)
    assert stats.probability_of_improvement_ci(const, const, reps=200) == (0.5, 0.5, 0.5)


def test_wilson_interval_known_values():
    lo, hi = stats.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert stats.wilson_interval(0, 20)[0] == 0.0 and stats.wilson_interval(20, 20)[1] == pytest.approx(1.0)
    assert stats.wilson_interval(20, 20)[0] == pytest.approx(0.8389, abs=1e-4)


def test_performance_profile():
    taus = np.linspace(0, 100, 11)
    prof, lo, hi = stats.performance_profile(_cols(X), taus, reps=500)
    direct = [(X.ravel() > t).mean() for t in taus]
    assert np.allclose(prof, direct)
    assert np.all(lo <= prof + 1e-12) and np.all(prof <= hi + 1e-12)
    assert np.all(np.diff(prof) <= 0)


def test_bad_input():
    with pytest.raises(ValueError, match="at least one task, each with at least one score"):
        stats.iqm_ci([np.array([])])
    with pytest.raises(ValueError, match="3 tasks against 2"):
        stats.probability_of_improvement(_cols(X), _cols(Y)[:2])
