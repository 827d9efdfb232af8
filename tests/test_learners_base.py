"""The learner base class (scikit-learn's estimator underneath), the one-sample path, names, files and the registry."""

from __future__ import annotations

import logging
import os
import stat
import sys
import textwrap
import warnings

import numpy as np
import pytest
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.exceptions import NotFittedError
from sklearn.metrics import r2_score

import learners
from learners import BaseLearner, MinMaxScaling, ModelFileError


class MeanLearner(BaseLearner):
    """Predicts the training mean (a minimal learner for these tests: only _predict)."""

    def __init__(self, *, shrink=0.0, label="m"):
        self.shrink = shrink
        self.label = label

    def fit(self, X, y, **names):
        X, Y = self._validate_fit(X, y, **names)
        self.mean_ = (1.0 - self.shrink) * Y.mean(axis=0)
        return self

    def _predict(self, X):
        self.calls = getattr(self, "calls", 0) + 1
        return np.tile(self.mean_, (X.shape[0], 1))

    def _get_state(self):
        return {**super()._get_state(), "mean": self.mean_}

    def _set_state(self, state):
        super()._set_state(state)
        self.mean_ = state.array("mean", shape=(self.n_outputs_,))


def test_a_learner_is_a_scikit_learn_regressor():
    est = MeanLearner(shrink=0.5)
    assert isinstance(est, BaseEstimator) and isinstance(est, RegressorMixin)
    assert learners.NotFittedError is NotFittedError  # the old name is scikit-learn's class
    assert est.get_params() == {"label": "m", "shrink": 0.5}
    assert est.set_params(label="x") is est and est.label == "x"
    assert repr(est) == "MeanLearner(label='x', shrink=0.5)"
    with pytest.raises(ValueError, match="Invalid parameter 'bogus'"):
        est.set_params(bogus=1)
    assert clone(est).get_params() == est.get_params()
    tags = est.__sklearn_tags__()
    assert tags.estimator_type == "regressor" and tags.target_tags.multi_output


def test_predict_shapes_follow_y():
    X = np.arange(10.0).reshape(5, 2)
    assert MeanLearner().fit(X, np.arange(5.0)).predict(X).shape == (5,)
    assert MeanLearner().fit(X, np.ones((5, 3))).predict(X).shape == (5, 3)
    assert MeanLearner().fit(X, np.ones((5, 3))).predict(X[:1]).shape == (1, 3)


@pytest.mark.parametrize(
    ("X", "y", "match"),
    [
        (np.ones((3, 2)), None, "requires y"),
        (np.ones(3), np.ones(3), "Expected 2D array"),
        (np.ones((0, 2)), np.ones(0), "0 sample"),
        (np.ones((3, 0)), np.ones(3), "0 feature"),
        (np.ones((3, 2)), np.ones(4), "inconsistent numbers of samples"),
        (np.array([[1.0, np.nan]]), np.ones(1), "Input X contains NaN"),
        (np.ones((2, 2)), np.array([1.0, np.inf]), "Input y contains infinity"),
        (np.ones((2, 2)) * 1j, np.ones(2), "Complex data"),
    ],
)
def test_bad_training_data_raises_scikit_learns_errors(X, y, match):
    with pytest.raises(ValueError, match=match):
        MeanLearner().fit(X, y)


def test_predict_checks():
    with pytest.raises(NotFittedError, match="not fitted"):
        MeanLearner().predict(np.ones((1, 2)))
    est = MeanLearner().fit(np.ones((4, 2)), np.ones(4))
    for Q in (np.ones((1, 3)), np.ones((5, 3))):  # the one-row path and the batch path say the same
        with pytest.raises(ValueError, match="X has 3 features, but MeanLearner is expecting 2 features"):
            est.predict(Q)
    for bad, match in ((np.nan, "Input X contains NaN"), (np.inf, "Input X contains infinity")):
        for n in (1, 4):
            with pytest.raises(ValueError, match=match):
                est.predict(np.full((n, 2), bad))


def test_score_is_scikit_learns_r2():
    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    est = MeanLearner(shrink=0.3).fit(X, Y)
    assert est.score(X, Y) == pytest.approx(r2_score(Y, est.predict(X)))
    assert est.score(X, Y) < 0.0  # a shrunk mean is worse than the mean


# ---------------------------------------------------------------------- the one-sample path
def test_predict_one_takes_one_sample_and_returns_every_output():
    X = np.arange(10.0).reshape(5, 2)
    single = MeanLearner().fit(X, np.arange(5.0))
    np.testing.assert_array_equal(single.predict_one(np.array([1.0, 2.0])), [2.0])  # always (n_outputs,)
    multi = MeanLearner().fit(X, np.arange(15.0).reshape(5, 3))
    for x in ([1.0, 2.0], (1, 2), np.array([[1.0, 2.0]]), np.array([1, 2], dtype=np.int32)):
        out = multi.predict_one(x)
        assert out.shape == (3,) and out.dtype == np.float64
        np.testing.assert_array_equal(out, multi.predict(np.atleast_2d(np.asarray(x, dtype=float)))[0])
    out[:] = 0.0  # a new array each call: the caller may keep or change it
    assert np.all(multi.predict_one([1.0, 2.0]) != 0.0)


@pytest.mark.parametrize(
    ("x", "error", "match"),
    [
        ([1.0, 2.0, 3.0], ValueError, "X has 3 features, but MeanLearner is expecting 2"),
        ([[1.0, 2.0], [3.0, 4.0]], ValueError, "one sample"),
        (5.0, ValueError, "one sample"),
        ([1.0, np.nan], ValueError, "contains NaN"),
        ([np.inf, 1.0], ValueError, "contains infinity"),
        (["a", "b"], TypeError, "real numbers"),
        ([1j, 2.0], TypeError, "real numbers"),
    ],
)
def test_predict_one_keeps_the_checks_that_matter(x, error, match):
    est = MeanLearner().fit(np.ones((4, 2)), np.ones(4))
    with pytest.raises(error, match=match):
        est.predict_one(x)


def test_predict_one_before_fit():
    with pytest.raises(NotFittedError, match="MeanLearner instance is not fitted yet"):
        MeanLearner().predict_one([0.0, 0.0])


# ---------------------------------------------------------------------- names of inputs and outputs
def test_names_given_to_fit_are_recorded_saved_and_checked(tmp_path):
    X, Y = np.arange(12.0).reshape(4, 3), np.ones((4, 2))
    est = MeanLearner().fit(X, Y, feature_names=["fx", "fy", "fz"], output_names=("q1", "q2"))
    assert list(est.feature_names_in_) == ["fx", "fy", "fz"] and est.output_names_ == ("q1", "q2")
    est.check_compatible(feature_names=["fx", "fy", "fz"], output_names=["q1", "q2"])
    est.check_compatible(n_features=3, n_outputs=2)
    for kwargs, match in [(dict(feature_names=["fx", "fz", "fy"]), "trained on inputs.*2 differ: 'fz' at 1, 'fy' at 2"),
                          (dict(n_features=6), "trained on 3 inputs, not 6"),
                          (dict(feature_names=["fx", "fy"]), "trained on 3 inputs, not 2"),
                          (dict(output_names=["q2", "q1"]), "trained on outputs"),
                          (dict(n_outputs=6), "trained on 2 outputs, not 6")]:
        with pytest.raises(ValueError, match=match):
            est.check_compatible(**kwargs)
    # Names given by keyword do not make plain-array queries warn (there is no frame to name them).
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        est.predict(X)
        est.predict(X[:1])
        est.predict_one(X[0])
    loaded = MeanLearner.load(est.save(tmp_path / "named.npz"))
    assert list(loaded.feature_names_in_) == ["fx", "fy", "fz"] and loaded.output_names_ == ("q1", "q2")
    with pytest.raises(ValueError, match="trained on inputs"):
        loaded.check_compatible(feature_names=["tx", "ty", "tz"])
    # Refitting without names forgets them.
    again = est.fit(X, Y)
    assert not hasattr(again, "feature_names_in_") and not hasattr(again, "output_names_")


def test_a_model_without_names_is_checked_by_count_unless_strict():
    est = MeanLearner().fit(np.ones((4, 2)), np.ones(4))
    est.check_compatible(feature_names=["a", "b"])
    with pytest.raises(ValueError, match="recorded no names"):
        est.check_compatible(feature_names=["a", "b"], strict=True)
    with pytest.raises(ValueError, match="trained on 2 inputs, not 3"):
        est.check_compatible(feature_names=["a", "b", "c"])
    with pytest.raises(NotFittedError):
        MeanLearner().check_compatible(n_features=2)


@pytest.mark.parametrize(
    ("names", "error", "match"),
    [(["a"], ValueError, "must have 2 names"), (["a", "a"], ValueError, "must not repeat"),
     ("ab", TypeError, "sequence of strings"), ([1, 2], TypeError, "strings only")],
)
def test_bad_names_are_refused(names, error, match):
    with pytest.raises(error, match=match):
        MeanLearner().fit(np.ones((4, 2)), np.ones(4), feature_names=names)


# ---------------------------------------------------------------------- files
def test_save_load_round_trip_without_pickle(tmp_path):
    est = MeanLearner(shrink=0.25).fit(np.ones((4, 2)), np.arange(8.0).reshape(4, 2))
    path = est.save(tmp_path / "m.npz")
    assert path == tmp_path / "m.npz"
    with np.load(path, allow_pickle=False) as archive:
        assert "header" in archive.files
    loaded = MeanLearner.load(path)
    assert loaded.get_params() == est.get_params()
    np.testing.assert_array_equal(loaded.predict(np.zeros((2, 2))), est.predict(np.zeros((2, 2))))
    with pytest.raises(NotFittedError):
        MeanLearner().save(tmp_path / "unfitted.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelFileError, match="junk.npz.*not a learner file"):
        MeanLearner.load(tmp_path / "junk.npz")


def test_model_files_get_the_umasks_mode_through_ftkit_io(tmp_path):
    """One atomic writer for the project: a model file is an ordinary file (0644 under umask 022)."""
    est = MeanLearner().fit(np.ones((4, 2)), np.ones(4))
    old = os.umask(0o022)
    try:
        path = est.save(tmp_path / "mode.npz")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["mode.npz"]  # no temporary left behind
    os.mkfifo(tmp_path / "fifo.npz")
    with pytest.raises(ValueError, match="FIFO"):  # ftkit.io refuses to replace what is not a regular file
        est.save(tmp_path / "fifo.npz")


def test_nested_estimator_parameters_survive_the_file(tmp_path):
    from learners import LWRQ, QCorrector

    g = np.linspace(-0.05, 0.05, 6)
    X = np.stack(np.meshgrid(0.95 + g, g), axis=-1).reshape(-1, 2)
    model = LWRQ(tau=0.05, corrector=QCorrector(epsilon=0.2, region=(0.018, 0.024), random_state=3))
    model.fit(X, X * 2.0)
    loaded = learners.load(model.save(tmp_path / "nested.npz"))
    assert isinstance(loaded.corrector, QCorrector) and loaded.corrector is not model.corrector
    assert loaded.get_params()["corrector__epsilon"] == 0.2
    assert loaded.get_params()["corrector__region"] == (0.018, 0.024)  # tuples stay tuples
    assert repr(loaded) == repr(model)


def test_min_max_scaling_round_trip_and_constant_columns():
    X = np.array([[1.0, 5.0, 2.0], [3.0, 5.0, 4.0], [2.0, 5.0, 3.0]])
    scaling = MinMaxScaling().fit(X)
    Z = scaling.transform(X)
    assert Z.min() == 0.0 and Z[:, [0, 2]].max() == 1.0
    np.testing.assert_allclose(scaling.inverse_transform(Z), X)
    restored = MinMaxScaling.from_state(scaling.state("x"), "x")
    np.testing.assert_array_equal(restored.transform(X), Z)


# ---------------------------------------------------------------------- registry
def test_registry_knows_the_builtins():
    assert {"lwpls", "lwpr"} <= set(learners.available())
    with pytest.raises(ValueError, match="no learner named 'nope'; available"):
        learners.get("nope")
    with pytest.raises(TypeError, match="name must be a string"):
        learners.get(3)


def test_registry_finds_an_installed_plug_in(tmp_path, monkeypatch):
    package = tmp_path / "tiny_plugin"
    package.mkdir()
    (package / "__init__.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from learners import BaseLearner

            class Zero(BaseLearner):
                def __init__(self):
                    pass
                def fit(self, X, y):
                    self._validate_fit(X, y)
                    return self
                def _predict(self, X):
                    return np.zeros((X.shape[0], self.n_outputs_))
            """
        )
    )
    dist = tmp_path / "tiny_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: tiny-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[ftkit.learners]\nzero = tiny_plugin:Zero\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "zero" in learners.available()
    cls = learners.get("zero")
    est = cls().fit(np.ones((3, 2)), np.ones(3))
    np.testing.assert_array_equal(est.predict(np.ones((2, 2))), [0.0, 0.0])
    np.testing.assert_array_equal(est.predict_one([1.0, 1.0]), [0.0])
    path = est.save(tmp_path / "zero.npz")
    assert type(learners.load(path)).__name__ == "Zero"
    sys.modules.pop("tiny_plugin", None)


def test_registry_load_refuses_an_unknown_class(tmp_path):
    path = MeanLearner().fit(np.ones((3, 2)), np.ones(3)).save(tmp_path / "mean.npz")
    with pytest.raises(ModelFileError, match="holds a MeanLearner, which no registered learner provides"):
        learners.load(path)
    with pytest.raises(ModelFileError, match="holds a MeanLearner, not a LWR"):
        learners.LWR.load(path)


# ---------------------------------------------------------------------- every built-in learner
BUILTINS = ["lwpls", "lwpr", "lwr", "lwr_q"]


def _smooth(n, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0.0, 1.0, size=(n, 2))
    Y = np.column_stack([np.sin(3.0 * X[:, 0]) + X[:, 1] ** 2, np.cos(2.0 * X[:, 1]) * X[:, 0]])
    return X, Y


def test_the_builtins_are_registered():
    assert set(BUILTINS) <= set(learners.available())


@pytest.mark.parametrize("name", BUILTINS)
def test_save_load_round_trip_predicts_identically(name, tmp_path, caplog):
    caplog.set_level(logging.ERROR, logger="learners")  # LWRQ's corrector is not the point here
    X, Y = _smooth(300, 1)
    cls = learners.get(name)
    est = cls(scale="minmax").fit(X, Y)
    path = est.save(tmp_path / f"{name}.npz")
    Q = _smooth(50, 2)[0]
    for loaded in (learners.load(path), cls.load(path)):
        assert type(loaded) is cls
        assert loaded.get_params() == est.get_params()
        np.testing.assert_array_equal(loaded.predict(Q), est.predict(Q))


@pytest.mark.parametrize("name", ["lwpls", "lwr", "lwr_q"])
@pytest.mark.parametrize("options", [{}, {"scale": "minmax"}], ids=["plain", "minmax"])
def test_one_query_path_equals_the_batch_path(name, options, caplog):
    """The compiled one-query kernels compute what the vectorised batch path computes, to rounding."""
    caplog.set_level(logging.ERROR, logger="learners")
    X, Y = _smooth(400, 5)
    Q = np.vstack([_smooth(40, 6)[0], [[5.0, -3.0]], X[:3]])  # inside, far outside, on training points
    cls = learners.get(name)
    variants = [cls(**options)]
    if name != "lwpls":
        variants += [cls(tau=0.1, n_neighbors=30, **options), cls(tau=0.1, max_distance=0.15, **options),
                     cls(tau=0.1, max_distance=0.15, n_neighbors=10, fallback="mean", **options)]
    else:
        variants += [cls(n_neighbors=None, weight_cutoff=0.0, h=30.0, **options), cls(n_neighbors=5, **options)]
    for est in variants:
        for y in (Y, Y[:, 0]):
            est.fit(X, y)
            batch = est.predict(Q).reshape(len(Q), -1)
            one = np.array([est.predict_one(q) for q in Q])
            rows = np.vstack([est.predict(q[None]).reshape(1, -1) for q in Q])
            np.testing.assert_allclose(one, batch, rtol=1e-10, atol=1e-12, err_msg=repr(est))
            np.testing.assert_array_equal(rows, one)


def _ten_inputs(n, seed):
    """Two relevant inputs and eight small irrelevant ones, as the benchmark's 10-input cross."""
    rng = np.random.default_rng(seed)
    X = np.hstack([rng.uniform(-1.0, 1.0, size=(n, 2)), 0.05 * rng.standard_normal((n, 8))])
    Y = np.column_stack([np.exp(-10.0 * X[:, 0] ** 2) + np.exp(-50.0 * X[:, 1] ** 2), X[:, 0] * X[:, 1]])
    return X, Y + 0.05 * rng.standard_normal(Y.shape)


@pytest.mark.parametrize("name", ["lwpls", "lwr", "lwr_q"])
@pytest.mark.parametrize("search", ["tree", "brute force"])
def test_one_query_path_equals_the_batch_path_in_ten_inputs(name, search, caplog):
    """In 10-D, with enough samples for the brute-force neighbour search, both searches give the batch result."""
    caplog.set_level(logging.ERROR, logger="learners")
    if learners._base._one_query_kernels() is None:
        pytest.skip("numba is not installed: the numpy path answers one query")
    X, Y = _ten_inputs(1500, 11)
    Q = np.vstack([_ten_inputs(30, 12)[0], 4.0 * np.ones((1, 10)), X[:3]])  # inside, far outside, on samples
    cls = learners.get(name)
    if name == "lwpls":
        variants = [cls(), cls(scale=None), cls(n_neighbors=None, h=20.0), cls(n_neighbors=None, weight_cutoff=0.0, h=20.0)]
    else:
        variants = [cls(tau=0.05, n_neighbors=100), cls(tau=0.1, max_distance=0.4, scale="minmax"),
                    cls(tau=0.1, max_distance=0.3, n_neighbors=30, fallback="mean")]
    # Each input twice, with other targets: ties at the k-th distance, which only the tree may break.
    doubled = np.vstack([X[:750]] * 2), np.vstack([Y[:750], Y[:750] + 0.05])
    tied = cls(n_neighbors=21, h=20.0) if name == "lwpls" else cls(tau=0.05, n_neighbors=31)  # odd: a pair split
    for (X, Y), est in [((X, Y), est) for est in variants] + [(doubled, tied), (doubled, variants[1])]:
        est.fit(X, Y)
        assert len(X) >= learners._lwr._BRUTE_MIN  # the fit timed the brute-force search against the tree
        est._brute = np.ascontiguousarray(est._Xn.T) if search == "brute force" else None
        batch = est.predict(Q)
        one = np.array([est.predict_one(q) for q in np.vstack([Q, X[:3]])])
        np.testing.assert_allclose(one, est.predict(np.vstack([Q, X[:3]])), rtol=1e-10, atol=1e-12, err_msg=repr(est))
        assert np.ptp(batch[:30, 0]) > 0.1  # local models, not one constant


def test_brute_force_neighbours_are_the_kd_trees():
    """``_local_numba.nearest`` finds the set cKDTree.query(k, distance_upper_bound) finds, padding dropped."""
    kernels = learners._base._one_query_kernels()
    if kernels is None:
        pytest.skip("numba is not installed")
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    for d, n in ((1, 50), (2, 700), (10, 3000)):
        X = rng.uniform(0.0, 1.0, size=(n, d))
        tree, Xt = cKDTree(X), np.ascontiguousarray(X.T)
        for q in rng.uniform(-0.2, 1.2, size=(15, d)):
            for k, bound in ((1, np.inf), (7, np.inf), (60, 0.3), (n, 0.25), (n + 5, np.inf), (20, 1e-3)):
                dist, idx = tree.query(q, k=k, distance_upper_bound=bound)
                expected = set(np.atleast_1d(idx)[np.isfinite(np.atleast_1d(dist))].tolist())
                found, unique = kernels.nearest(Xt, q, k, bound * bound)
                assert unique and found.dtype == np.int64
                assert len(found) == len(expected) and set(found.tolist()) == expected, (d, n, k, bound)
    # Ties at the k-th distance (duplicated inputs, a grid): which ones the tree keeps is its own choice, so
    # the brute-force answer says it is not unique; a tie inside the k nearest is no ambiguity.
    g = np.linspace(0.0, 1.0, 11)
    grid = np.ascontiguousarray(np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2).T)
    centre = np.array([0.5, 0.5])
    assert kernels.nearest(grid, centre, 5, np.inf)[1]  # the centre and its 4 neighbours at 0.1
    assert not kernels.nearest(grid, centre, 3, np.inf)[1]  # 2 of those 4
    assert not kernels.nearest(grid, centre + [0.05, 0.05], 2, np.inf)[1]  # 4 at the same distance
    assert kernels.nearest(grid, centre + [0.05, 0.05], 4, np.inf)[1]
    doubled = np.ascontiguousarray(np.hstack([Xt, Xt]))
    idx, unique = kernels.nearest(doubled, Xt[:, 0] + 1e-3, 3, np.inf)
    assert not unique and len(idx) == 3


@pytest.mark.parametrize("name", BUILTINS)
def test_minmax_scaling_makes_the_units_of_an_input_irrelevant(name, caplog):
    """Rescaling one input by 1e4 leaves the predictions unchanged with ``scale="minmax"``."""
    caplog.set_level(logging.ERROR, logger="learners")  # LWRQ's corrector is not the point here
    X, Y = _smooth(2000, 3)
    Q = _smooth(200, 4)[0]
    stretch = np.array([1.0, 1e4])
    cls = learners.get(name)
    plain = cls(scale="minmax").fit(X, Y)
    with warnings.catch_warnings(record=True) as caught:  # LWPR says what the spans do to its parameters
        warnings.simplefilter("always")
        stretched = cls(scale="minmax").fit(X * stretch, Y)
    assert all("minmax" in str(w.message) for w in caught) and (len(caught) == 1) == (name == "lwpr")
    np.testing.assert_allclose(stretched.predict(Q * stretch), plain.predict(Q), rtol=1e-7, atol=1e-9)
    # ... and the common predictions are good ones, not a constant that would pass trivially.
    assert plain.score(Q, np.column_stack([np.sin(3.0 * Q[:, 0]) + Q[:, 1] ** 2,
                                           np.cos(2.0 * Q[:, 1]) * Q[:, 0]])) > 0.95


def test_fit_and_load_ready_the_one_query_kernels_with_the_types_queries_use(tmp_path, caplog):
    """A loop's first query must not compile: fit and load compile (or load) the one specialisation queries use."""
    caplog.set_level(logging.ERROR, logger="learners")
    from learners._base import _one_query_kernels

    kernels = _one_query_kernels()
    if kernels is None:
        pytest.skip("numba is not installed: the numpy path answers one query")
    small, large = _smooth(300, 7), _smooth(1200, 8)  # the brute-force search is timed from 1000 samples on
    for name, kernel in (("lwr", kernels.lwr_at), ("lwpls", kernels.lwpls_at), ("lwr_q", kernels.lwr_at)):
        cls = learners.get(name)
        for (X, Y), options in ((small, {}), (small, {"scale": "minmax"}), (small, {"n_neighbors": 20}),
                                (large, {"n_neighbors": 20}), (large, {"max_distance": 0.2})):
            if name == "lwpls" and "max_distance" in options:
                options = {"n_neighbors": None}
            model = cls(**options).fit(X, Y)
            ready = {f: set(f.signatures) for f in (kernel, kernels.nearest)}
            assert ready[kernel]
            if len(X) >= 1000:
                assert ready[kernels.nearest]
            loaded = cls.load(model.save(tmp_path / f"{name}.npz"))
            for est in (model, loaded):
                for brute in (False, True) if len(X) >= 1000 else (False,):
                    est._brute = np.ascontiguousarray(est._Xn.T) if brute else None
                    for q in np.vstack([X[:5], [[9.0, -9.0]]]):
                        est.predict_one(q)
                        est.predict_one(list(q))
                    est.predict(X[:1])
            for f, signatures in ready.items():
                assert set(f.signatures) == signatures, f"{name}: a query compiled a new specialisation"
