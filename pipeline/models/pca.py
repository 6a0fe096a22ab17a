"""Principal component analysis keeping a fraction of the eigen-energy.

The paper reduces its pose vectors "using PCA, keeping 95% of the eigenenergy": the
smallest number of principal directions whose variances (eigenvalues of the data
covariance) add up to at least ``energy`` of the total variance.

Serialisation is by plain arrays (:meth:`PCA.to_arrays` / :meth:`PCA.from_arrays`) so that a
model file is an ``.npz`` loaded with ``allow_pickle=False``.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .arrays import array_key, as_frames, get_array


class PCA:
    """Principal component analysis by singular value decomposition of the centred data.

    Parameters
    ----------
    energy : fraction of the total variance to keep, in (0, 1]; the number of components is
        the smallest ``K`` with ``sum(explained_variance_ratio_[:K]) >= energy``.
    max_components : optional upper bound on ``K``.

    Attributes (after :meth:`fit`)
    ------------------------------
    mean_ : (D,) the data mean.
    components_ : (K, D) principal directions, orthonormal rows, by decreasing variance; the
        sign of each row is fixed so that its largest-magnitude entry is positive.
    explained_variance_ : (K,) variance along each direction (unbiased, divided by N - 1).
    explained_variance_ratio_ : (K,) that variance as a fraction of the total variance.
    n_components_ : K.
    """

    def __init__(self, energy: float = 0.95, max_components: int | None = None):
        self.energy = energy
        self.max_components = max_components

    def fit(self, X: np.ndarray) -> "PCA":
        """Fit to ``X`` of shape ``(N, D)``, ``N >= 2`` frames of ``D`` dimensions."""
        if not 0.0 < self.energy <= 1.0:
            raise InputError("energy", f"must lie in (0, 1], got {self.energy!r}")
        if self.max_components is not None and int(self.max_components) < 1:
            raise InputError("max_components", f"must be at least 1, got {self.max_components!r}")
        X = as_frames(X, "X", min_frames=0)
        n_frames, n_dims = X.shape
        if n_frames < 2:
            raise InputError("X", f"needs at least 2 frames to estimate a variance, got {n_frames}")

        self.mean_ = X.mean(axis=0)
        _, singular, vt = np.linalg.svd(X - self.mean_, full_matrices=False)
        variance = singular**2 / (n_frames - 1)
        total = variance.sum()
        if total <= 0.0:
            raise InputError("X", "has no variance (all frames are identical)")
        ratio = variance / total

        # Smallest K reaching the energy; the tolerance stops energy=1.0 from failing on rounding.
        n_keep = int(np.searchsorted(np.cumsum(ratio), self.energy - 1e-12) + 1)
        n_keep = min(n_keep, len(variance))
        if self.max_components is not None:
            n_keep = min(n_keep, int(self.max_components))

        components = vt[:n_keep]
        largest = np.argmax(np.abs(components), axis=1)
        components = components * np.sign(components[np.arange(n_keep), largest])[:, None]

        self.components_ = components
        self.explained_variance_ = variance[:n_keep]
        self.explained_variance_ratio_ = ratio[:n_keep]
        self.n_components_ = n_keep
        return self

    def transform(self, X: np.ndarray) -> np.ndarray:
        """Coefficients of ``X`` ``(N, D)`` along the components: ``(N, K)``."""
        X = as_frames(X, "X", n_dims=self._fitted().shape[1], min_frames=0)
        return (X - self.mean_) @ self.components_.T

    def fit_transform(self, X: np.ndarray) -> np.ndarray:
        """:meth:`fit` then :meth:`transform` the same ``X``: ``(N, K)``."""
        return self.fit(X).transform(X)

    def inverse_transform(self, Z: np.ndarray) -> np.ndarray:
        """Data vectors ``(N, D)`` from coefficients ``Z`` ``(N, K)`` (the projection of the original)."""
        Z = as_frames(Z, "Z", n_dims=self._fitted().shape[0], min_frames=0)
        return Z @ self.components_ + self.mean_

    # -- serialisation ------------------------------------------------------------------------

    def to_arrays(self, prefix: str = "pca") -> dict[str, np.ndarray]:
        """The fitted model as named arrays ``"{prefix}.mean"`` etc., for ``np.savez``."""
        self._fitted()
        return {
            array_key(prefix, "mean"): self.mean_,
            array_key(prefix, "components"): self.components_,
            array_key(prefix, "explained_variance"): self.explained_variance_,
            array_key(prefix, "explained_variance_ratio"): self.explained_variance_ratio_,
            array_key(prefix, "energy"): np.asarray(float(self.energy)),
        }

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "pca") -> "PCA":
        """Rebuild a model saved by :meth:`to_arrays` (``arrays``: a dict or an ``NpzFile``)."""
        pca = cls(energy=float(get_array(arrays, prefix, "energy")))
        pca.mean_ = get_array(arrays, prefix, "mean").astype(float)
        pca.components_ = get_array(arrays, prefix, "components").astype(float)
        pca.explained_variance_ = get_array(arrays, prefix, "explained_variance").astype(float)
        pca.explained_variance_ratio_ = get_array(arrays, prefix, "explained_variance_ratio").astype(float)
        k = pca.components_.shape[0] if pca.components_.ndim == 2 else -1
        if (pca.mean_.ndim != 1 or k < 1 or pca.components_.shape[1] != pca.mean_.shape[0]
                or pca.explained_variance_.shape != (k,) or pca.explained_variance_ratio_.shape != (k,)):
            raise InputError(array_key(prefix, "components"),
                             f"inconsistent shapes: mean {pca.mean_.shape}, components {pca.components_.shape}, "
                             f"explained_variance {pca.explained_variance_.shape}")
        pca.n_components_ = k
        return pca

    def _fitted(self) -> np.ndarray:
        if not hasattr(self, "components_"):
            raise RuntimeError("PCA is not fitted yet; call fit(X) first")
        return self.components_


