import io

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.models.pca import PCA


def low_rank_data(n=400, d=12, rank=4, noise=0.05, seed=0):
    rng = np.random.default_rng(seed)
    scales = np.array([3.0, 2.0, 1.0, 0.5])[:rank]
    latent = rng.standard_normal((n, rank)) * scales
    mixing = np.linalg.qr(rng.standard_normal((d, d)))[0][:rank]
    return latent @ mixing + noise * rng.standard_normal((n, d)) + rng.normal(size=d)


def test_keeps_the_smallest_number_of_components_reaching_the_energy():
    X = low_rank_data()
    pca = PCA(energy=0.95).fit(X)
    eigenvalues = np.linalg.eigvalsh(np.cov(X.T))[::-1]
    ratio = np.cumsum(eigenvalues) / eigenvalues.sum()
    expected = int(np.argmax(ratio >= 0.95)) + 1
    assert pca.n_components_ == expected
    assert pca.explained_variance_ == pytest.approx(eigenvalues[:expected], rel=1e-10)
    assert pca.explained_variance_ratio_.sum() >= 0.95
    assert pca.explained_variance_ratio_[:-1].sum() < 0.95
    assert pca.components_.shape == (expected, X.shape[1])
    assert pca.mean_ == pytest.approx(X.mean(axis=0))


def test_components_are_orthonormal_eigenvectors_of_the_covariance():
    X = low_rank_data()
    pca = PCA(energy=0.99).fit(X)
    assert pca.components_ @ pca.components_.T == pytest.approx(np.eye(pca.n_components_), abs=1e-12)
    cov = np.cov(X.T)
    for vector, value in zip(pca.components_, pca.explained_variance_):
        assert cov @ vector == pytest.approx(value * vector, abs=1e-9)


def test_transform_and_inverse():
    X = low_rank_data()
    full = PCA(energy=1.0).fit(X)
    assert full.inverse_transform(full.transform(X)) == pytest.approx(X, abs=1e-10)

    pca = PCA(energy=0.95).fit(X)
    Z = pca.transform(X)
    assert Z.shape == (len(X), pca.n_components_)
    assert Z.mean(axis=0) == pytest.approx(np.zeros(pca.n_components_), abs=1e-10)
    assert Z.var(axis=0, ddof=1) == pytest.approx(pca.explained_variance_, rel=1e-10)
    # the residual variance is exactly the energy left out
    residual = X - pca.inverse_transform(Z)
    lost = residual.var(axis=0, ddof=1).sum() / X.var(axis=0, ddof=1).sum()
    assert lost == pytest.approx(1.0 - pca.explained_variance_ratio_.sum(), rel=1e-8)


def test_max_components_caps_and_energy_one_keeps_all_variance():
    X = low_rank_data(noise=0.0)
    assert PCA(energy=1.0).fit(X).n_components_ == 4  # exactly rank 4
    assert PCA(energy=1.0, max_components=2).fit(X).n_components_ == 2


def test_sign_is_deterministic():
    X = low_rank_data()
    a = PCA().fit(X).components_
    b = PCA().fit(X[::-1]).components_
    assert a == pytest.approx(b, abs=1e-10)
    assert np.all(a[np.arange(len(a)), np.abs(a).argmax(axis=1)] > 0)


def test_round_trip_through_npz():
    X = low_rank_data()
    pca = PCA(energy=0.9).fit(X)
    buffer = io.BytesIO()
    np.savez(buffer, **pca.to_arrays("pose_pca"))
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as arrays:
        assert set(arrays.files) >= {"pose_pca.mean", "pose_pca.components"}
        loaded = PCA.from_arrays(arrays, "pose_pca")
    assert loaded.n_components_ == pca.n_components_
    assert loaded.energy == pca.energy
    assert loaded.transform(X) == pytest.approx(pca.transform(X))


def test_missing_array_is_named():
    arrays = PCA().fit(low_rank_data()).to_arrays("p")
    del arrays["p.components"]
    with pytest.raises(InputError, match="p.components"):
        PCA.from_arrays(arrays, "p")


@pytest.mark.parametrize(
    "X, message",
    [
        (np.zeros(10), "2-D"),
        (np.ones((5, 3)), "no variance"),
        (np.ones((1, 3)), "at least 2 frames"),
        (np.array([[0.0, np.nan], [1.0, 2.0]]), "NaN"),
    ],
)
def test_bad_data_is_reported(X, message):
    with pytest.raises(InputError, match=message):
        PCA().fit(X)


def test_bad_parameters_and_shapes_are_reported():
    X = low_rank_data()
    with pytest.raises(InputError, match="energy"):
        PCA(energy=1.5).fit(X)
    pca = PCA().fit(X)
    with pytest.raises(InputError, match="12 columns"):
        pca.transform(X[:, :5])
    with pytest.raises(InputError, match="Z"):
        pca.inverse_transform(np.zeros((3, pca.n_components_ + 1)))
