r"""Product proposals on the unit cube, in the families of the spec's own distributions.

Each coordinate gets a family that contains its nominal distribution, so the cross-entropy
method starts at the nominal and every update is a weighted maximum-likelihood fit:

* ``uniform`` coordinates: a Beta(a, b) on ``u`` (nominal: Beta(1, 1)), the weighted maximum
  likelihood fit: Newton's method on
  :math:`\psi(a) - \psi(a+b) = \overline{\log u}`, :math:`\psi(b) - \psi(a+b) = \overline{\log(1-u)}`
  from the moment fit (the likelihood, unlike the moments, keeps density where the elite
  reaches the edge of the cube, which the importance weights need);
* ``normal`` coordinates: :math:`z = \Phi^{-1}(u) \sim N(\mu, \sigma^2)` (nominal N(0, 1)),
  density on ``u`` :math:`\varphi((z-\mu)/\sigma)/(\sigma\,\varphi(z))`;
* ``choice`` coordinates: category :math:`k` with probability :math:`p_k` (nominal 1/n), ``u``
  uniform inside its cell, density on ``u`` :math:`n\,p_k`.

The density is relative to the nominal (which is 1 on the cube), so the likelihood ratio of a
draw is ``exp(-log_density(u))``. Updates are smoothed, :math:`v \leftarrow \alpha\,v_{new} +
(1 - \alpha)\,v` on (a, b), on (mu, sigma^2) and on the probabilities, and kept away from
degenerate fits by the bounds below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from mj_transport.falsify.space import Space

__all__ = ["ProductProposal"]

U_EPS = 1e-9  # keeps log u and Phi^-1(u) finite
VAR_MIN = 1e-4  # floor of a Beta coordinate's variance (std 0.01 on the cube)
AB_RANGE = (0.2, 1e3)  # bounds of a Beta parameter
SIGMA_MIN = 0.05  # floor of a normal coordinate's sigma (in z)
P_MIN = 1e-3  # floor of a category's probability


@dataclass
class ProductProposal:
    """Independent coordinates: Beta on ``uniform``, normal in z on ``normal``, categorical on ``choice``.

    Attributes:
        space: the cube.
        first: per coordinate, the Beta a (``uniform``) or mu (``normal``); unused for ``choice``.
        second: per coordinate, the Beta b or sigma^2.
        probs: per coordinate, the category probabilities (``choice``), else an empty array.
    """

    space: Space
    first: np.ndarray
    second: np.ndarray
    probs: list[np.ndarray]

    @classmethod
    def nominal(cls, space: Space) -> ProductProposal:
        """The campaign's own distribution (density 1 on the cube)."""
        first = np.array([1.0 if d.kind == "uniform" else 0.0 for d in space.dims])
        second = np.ones(space.d)
        probs = [np.full(d.n, 1.0 / d.n) if d.kind == "choice" else np.empty(0) for d in space.dims]
        return cls(space, first, second, probs)

    def _beta(self, i: int) -> tuple[float, float]:
        return float(self.first[i]), float(self.second[i])

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` points, shape ``(n, d)``."""
        out = np.empty((n, self.space.d))
        for i, dim in enumerate(self.space.dims):
            if dim.kind == "uniform":
                a, b = self._beta(i)
                out[:, i] = rng.beta(a, b, n)
            elif dim.kind == "normal":
                z = rng.normal(self.first[i], np.sqrt(self.second[i]), n)
                out[:, i] = special.ndtr(z)
            else:
                k = rng.choice(dim.n, size=n, p=self.probs[i])
                out[:, i] = (k + rng.random(n)) / dim.n
        return np.clip(out, U_EPS, 1.0 - U_EPS)

    def log_density(self, U: np.ndarray) -> np.ndarray:
        """Log density relative to the nominal at each row of ``U`` (shape ``(n,)``)."""
        U = np.clip(np.atleast_2d(np.asarray(U, dtype=float)), U_EPS, 1.0 - U_EPS)
        out = np.zeros(len(U))
        for i, dim in enumerate(self.space.dims):
            u = U[:, i]
            if dim.kind == "uniform":
                a, b = self._beta(i)
                out += (a - 1.0) * np.log(u) + (b - 1.0) * np.log1p(-u) - special.betaln(a, b)
            elif dim.kind == "normal":
                z = special.ndtri(u)
                s = np.sqrt(self.second[i])
                out += -0.5 * ((z - self.first[i]) / s) ** 2 - np.log(s) + 0.5 * z**2
            else:
                k = np.minimum((u * dim.n).astype(int), dim.n - 1)
                out += np.log(dim.n * self.probs[i][k])
        return out

    def fit(
        self, U: np.ndarray, weights: np.ndarray | None = None, smoothing: float = 1.0, p_min: float = P_MIN
    ) -> ProductProposal:
        """The weighted maximum-likelihood (moment) fit to ``U``, smoothed toward this proposal.

        Args:
            U: the elite points, shape ``(n, d)``, ``n >= 1``.
            weights: non-negative weights (likelihood ratios), or None for equal weights.
            smoothing: alpha in (0, 1]; 1 takes the new fit as it is.
            p_min: floor of a category's probability (a search keeps every category alive).
        """
        U = np.clip(np.atleast_2d(np.asarray(U, dtype=float)), U_EPS, 1.0 - U_EPS)
        w = np.ones(len(U)) if weights is None else np.asarray(weights, dtype=float)
        if len(U) == 0 or not np.sum(w) > 0:
            return self
        w = w / np.sum(w)
        first, second = self.first.copy(), self.second.copy()
        probs = [p.copy() for p in self.probs]
        for i, dim in enumerate(self.space.dims):
            x = U[:, i]
            if dim.kind == "choice":
                k = np.minimum((x * dim.n).astype(int), dim.n - 1)
                counts = np.bincount(k, weights=w, minlength=dim.n)
                pk = np.maximum(smoothing * counts + (1.0 - smoothing) * probs[i], p_min)
                probs[i] = pk / pk.sum()
                continue
            if dim.kind == "normal":
                z = special.ndtri(x)
                m = float(np.sum(w * z))
                v = max(float(np.sum(w * (z - m) ** 2)), SIGMA_MIN**2)
            else:
                m, v = _beta_mle(x, w)
            first[i] = smoothing * m + (1.0 - smoothing) * first[i]
            second[i] = smoothing * v + (1.0 - smoothing) * second[i]
        return ProductProposal(self.space, first, second, probs)

    def widen(self, factor: float) -> ProductProposal:
        """The same proposal with each coordinate's spread times ``factor`` (means kept; choices as they are).

        A normal coordinate's sigma is multiplied by ``factor``; a Beta coordinate keeps its mean
        and its concentration a + b is divided by ``factor^2`` (its variance grows about
        ``factor^2``), never below a + b = 2 with the smaller parameter >= 1 kept >= 1.
        """
        first, second = self.first.copy(), self.second.copy()
        for i, dim in enumerate(self.space.dims):
            if dim.kind == "normal":
                second[i] *= factor**2
            elif dim.kind == "uniform":
                a, b = first[i], second[i]
                k = max((a + b) / factor**2, 2.0)
                first[i], second[i] = np.clip([a / (a + b) * k, b / (a + b) * k], *AB_RANGE)
        return ProductProposal(self.space, first, second, [p.copy() for p in self.probs])


def _beta_mle(x: np.ndarray, w: np.ndarray, iterations: int = 30) -> tuple[float, float]:
    """The weighted maximum-likelihood Beta(a, b) of points ``x`` in (0, 1), weights summing to 1."""
    m = float(np.sum(w * x))
    v = min(max(float(np.sum(w * (x - m) ** 2)), VAR_MIN), 0.95 * m * (1.0 - m))
    k = m * (1.0 - m) / v - 1.0
    theta = np.clip([m * k, (1.0 - m) * k], *AB_RANGE)
    g = np.array([np.sum(w * np.log(x)), np.sum(w * np.log1p(-x))])
    for _ in range(iterations):
        a, b = theta
        grad = g - (special.digamma(theta) - special.digamma(a + b))
        t_ab = special.polygamma(1, a + b)
        hess = np.array([[special.polygamma(1, a) - t_ab, -t_ab], [-t_ab, special.polygamma(1, b) - t_ab]])
        step = np.linalg.solve(hess, grad)  # the log-likelihood is concave: hess is the negative Hessian
        new = np.clip(theta + step, *AB_RANGE)
        if np.max(np.abs(new - theta)) < 1e-9 * np.max(theta):
            theta = new
            break
        theta = new
    # No narrower than the moment fit's floor (std 0.01 on the cube): a few elites must not collapse it.
    a, b = float(theta[0]), float(theta[1])
    mean = a / (a + b)
    k_max = mean * (1.0 - mean) / VAR_MIN - 1.0
    if a + b > k_max:
        a, b = mean * k_max, (1.0 - mean) * k_max
    return a, b
