"""The aggregate statistics against rliable's definitions on fixed data: rliable.metrics
directly where it imports, rliable.library (which needs arch < 8, broken under pandas 3)
through golden values made by tests/scores/data/make_rliable_golden.py."""

import json
from pathlib import Path

import numpy as np
import pytest

from cheetah3_gym.scores import stats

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


GOLDEN = json.loads((Path(__file__).parent / "data" / "rliable_golden.json").read_text())
GD = {k: np.array(v) for k, v in GOLDEN["data"].items()}
TAUS = np.array(GOLDEN["taus"])
REPS, SEED = GOLDEN["test_reps"], GOLDEN["test_seed"]


def _ours(name):
    """cheetah3_gym.scores.stats's (point, low, high) for the golden entry ``name`` (see
    tests/scores/data/make_rliable_golden.py): the episodes matrix bootstrapped over
    episodes within each task, the runs matrix over runs within each task."""
    kw = {"reps": REPS, "seed": SEED}
    return {
        "mean_episodes": lambda: stats.mean_ci(_cols(GD["episodes"]), **kw),
        "iqm_episodes": lambda: stats.iqm_ci(_cols(GD["episodes"]), **kw),
        "iqm_runs": lambda: stats.iqm_over_runs(GD["runs"], **kw),
        "mean_runs": lambda: stats.mean_ci(_cols(GD["runs"]), **kw),
        "poi": lambda: stats.probability_of_improvement_ci(_cols(GD["x"]), _cols(GD["y"]), **kw),
    }[name]()


@pytest.mark.parametrize("name", ["mean_episodes", "iqm_episodes", "iqm_runs", "mean_runs", "poi"])
def test_intervals_match_rliable_golden(name):
    """rliable 1.2.0's ``get_interval_estimates`` (stratified bootstrap, percentile, 95 %,
    50,000 resamples; golden values, since ``rliable.library`` does not import under
    pandas 3) and ours: the point estimate exactly; each endpoint within 4 standard
    deviations of the Monte-Carlo error of the two bootstraps (they draw different
    resamples), as the golden file states per endpoint."""
    g = GOLDEN["results"][name]
    point, lo, hi = _ours(name)
    assert point == pytest.approx(g["point"], abs=1e-12)
    tol_lo, tol_hi = g["tolerance"]
    assert abs(lo - g["ci_low"]) <= tol_lo and abs(hi - g["ci_high"]) <= tol_hi, (lo, hi, g)
    # The tolerance resolves the interval: well under a tenth of its width.
    assert max(tol_lo, tol_hi) < 0.1 * (g["ci_high"] - g["ci_low"])


@pytest.mark.parametrize("name, key", [("profile_episodes", "episodes"), ("profile_runs", "runs")])
def test_performance_profiles_match_rliable_golden(name, key):
    """rliable's ``create_performance_profile`` (score distributions, 95 % bands): the
    profile exactly, the bands within their Monte-Carlo tolerance (zero where the band
    sits on one value of the 1/(runs x tasks) lattice for every seed)."""
    g = GOLDEN["results"][name]
    prof, lo, hi = stats.performance_profile(_cols(GD[key]), TAUS, reps=REPS, seed=SEED)
    assert np.allclose(prof, g["profile"], atol=1e-12, rtol=0)
    tol = np.array(g["tolerance"])
    assert np.all(np.abs(lo - g["low"]) <= tol[0]) and np.all(np.abs(hi - g["high"]) <= tol[1])


def test_golden_points_match_rliable_metrics():
    """Where rliable imports (its metrics need no arch), the golden file's points are its."""
    rm = pytest.importorskip("rliable.metrics")
    r = GOLDEN["results"]
    assert rm.aggregate_mean(GD["episodes"]) == pytest.approx(r["mean_episodes"]["point"], abs=1e-12)
    assert rm.aggregate_iqm(GD["runs"]) == pytest.approx(r["iqm_runs"]["point"], abs=1e-12)
    assert rm.probability_of_improvement(GD["x"], GD["y"]) == pytest.approx(r["poi"]["point"], abs=1e-12)
    assert stats.mean_of_task_means(_cols(X)) == pytest.approx(rm.aggregate_mean(X), abs=1e-12)


def test_unstratified_bootstrap_misses_the_golden_interval():
    """Not a tautology: pooling the tasks before resampling (no strata) gives intervals
    far outside the tolerance, for the mean over episodes and the IQM over runs."""
    for name, m, fn in (("mean_episodes", GD["episodes"], np.mean), ("iqm_runs", GD["runs"], stats.iqm)):
        g = GOLDEN["results"][name]
        pooled = m.ravel()
        rng = np.random.default_rng(1)
        boot = [fn(pooled[rng.integers(0, pooled.size, pooled.size)]) for _ in range(2000)]
        lo, hi = np.percentile(boot, [2.5, 97.5])
        assert g["ci_low"] - lo > 10 * g["tolerance"][0] and hi - g["ci_high"] > 10 * g["tolerance"][1]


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
