"""Neural complexity C_N (Tononi, Sporns and Edelman) of a connection graph, in nats.

The paper grows a network only when C_N rises, so C_N is evaluated many times per growth
step; the exact value enumerates all 2^n subsets of neurons, which this module does with a
vectorised incremental Schur-complement scheme (no Python loop over subsets).

Conventions (see docs/complexity.md):

* Covariance model: x = W x + xi, xi ~ N(0, I), W = weight * A with ``A[i, j] = 1`` when an
  enabled connection runs j -> i, so COV = Q Q^T with Q = (I - W)^-1.
* H(X) = ln((2 pi e)^n |COV|) / 2, I(X) = sum_i H(x_i) - H(X) (equation 2),
  C_N(X) = sum_{k=1..n} [(k/n) I(X) - <I(X_j^k)>] (equation 3), natural logarithms.
* I(X) and C_N are invariant to rescaling each neuron, so everything after the covariance works
  on the correlation matrix R; then I(S) = -ln|R_S| / 2 and
  C_N = sum_k [<ln|R_S|>_k - (k/n) ln|R|] / 2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import combinations
from typing import TYPE_CHECKING, Literal

import numpy as np

from .api import SeedLike, as_seed_sequence
from .errors import ComplexityError

if TYPE_CHECKING:
    from .network import Network

__all__ = [
    "AUTO_EXACT_MAX_N",
    "DEFAULT_SAMPLES",
    "DEFAULT_WEIGHT",
    "EXACT_MAX_N",
    "PAPER_MATCHING_WEIGHT",
    "ComplexityEstimate",
    "covariance_from_connections",
    "entropy",
    "integration",
    "mean_subset_integrations",
    "network_complexity",
    "neural_complexity",
    "trusted_covariance",
]

Method = Literal["exact", "sampled", "auto"]

#: Constant weight given to every enabled connection: the 0/1 connection matrix itself, so no
#: free constant is introduced; every network ncframe trains is feed-forward, hence stable at 1.
DEFAULT_WEIGHT = 1.0
#: The weight at which the paper's starting network (5 inputs -> 2 outputs) has C_N = 6.89 nats
#: under our covariance model. A calibration, not a convention found in the paper.
PAPER_MATCHING_WEIGHT = 3.1946651464270484
#: ``method="auto"`` computes exactly up to this many neurons and samples beyond.
AUTO_EXACT_MAX_N = 24
#: ``method="exact"`` refuses larger systems (time and memory double with every neuron).
EXACT_MAX_N = 28
#: Random subsets drawn per subset size k by ``method="sampled"``.
DEFAULT_SAMPLES = 2000

_TWO_PI_E = 2.0 * math.pi * math.e
# Working-set budget (float64 entries) of one exact enumeration pass; larger systems are split.
_ENUM_BUDGET = 1 << 22
# Entries per chunk of gathered submatrices in the sampled estimator.
_SAMPLE_CHUNK = 1 << 21


class ComplexityEstimate(float):
    """C_N in nats: a ``float`` that also says how it was obtained.

    Being a float, it compares, adds and serialises like one (``json.dumps`` writes the number).
    ``stderr`` is the standard error of a sampled estimate and exactly 0.0 for an exact value;
    ``samples`` is the number of random subsets drawn per subset size (None when exact).
    """

    __slots__ = ("_stderr", "_method", "_samples")

    def __new__(cls, value: float, stderr: float = 0.0, method: str = "exact", samples: int | None = None):
        obj = super().__new__(cls, value)
        object.__setattr__(obj, "_stderr", float(stderr))
        object.__setattr__(obj, "_method", str(method))
        object.__setattr__(obj, "_samples", None if samples is None else int(samples))
        return obj

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("ComplexityEstimate is immutable")

    @property
    def value(self) -> float:
        return float(self)

    @property
    def stderr(self) -> float:
        return self._stderr

    @property
    def method(self) -> str:
        return self._method

    @property
    def samples(self) -> int | None:
        return self._samples

    def __repr__(self) -> str:
        return (
            f"ComplexityEstimate(value={float(self)!r}, stderr={self._stderr!r}, "
            f"method={self._method!r}, samples={self._samples!r})"
        )

    __str__ = float.__repr__

    def __reduce__(self):
        return (ComplexityEstimate, (float(self), self._stderr, self._method, self._samples))


# ------------------------------------------------------------------ covariance model
def covariance_from_connections(adjacency: np.ndarray, weight: float) -> np.ndarray:
    """Stationary covariance of x = weight * A x + xi with independent unit-variance noise xi.

    ``adjacency[i, j]`` is 1 when an enabled connection runs from neuron j to neuron i. A
    feed-forward (acyclic) graph is nilpotent, so any weight works; a recurrent one needs
    spectral radius * |weight| < 1, otherwise the Neumann series Q = I + W + W^2 + ... (noise
    propagated round the loops again and again) diverges and no stationary covariance exists.
    """
    a = np.asarray(adjacency, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ComplexityError(f"adjacency must be a square matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ComplexityError("adjacency contains NaN or infinite entries; use 0/1 connection flags")
    if not isinstance(weight, (int, float, np.integer, np.floating)) or isinstance(weight, bool):
        raise ComplexityError(f"weight must be a real number, got {weight!r}")
    weight = float(weight)
    if not math.isfinite(weight):
        raise ComplexityError(f"weight must be finite, got {weight}")
    n = a.shape[0]
    if weight != 0.0 and not _is_acyclic(a != 0):
        radius = float(np.max(np.abs(np.linalg.eigvals(a))))
        if radius * abs(weight) >= 1.0 - 1e-12:
            raise ComplexityError(
                f"the connection graph is recurrent with spectral radius {radius:.6g}; at weight {weight:g} "
                f"(radius * |weight| = {radius * abs(weight):.6g} >= 1) noise fed around its loops "
                f"(Q = I + W + W^2 + ...) grows without bound, so there is no stationary covariance. Use a weight with |weight| < {1.0 / radius:.6g}."
            )
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            q = np.linalg.solve(np.eye(n) - weight * a, np.eye(n))
            cov = q @ q.T
    except np.linalg.LinAlgError:
        q = cov = np.full((n, n), np.nan)
    if not np.all(np.isfinite(cov)):
        raise ComplexityError(
            f"at weight {weight:g} the covariance (I - W)^-1 (I - W)^-T of this {n}-neuron network overflows or "
            "cannot be solved in float64; use a smaller weight (the default is 1)"
        )
    return (cov + cov.T) / 2.0


def _is_acyclic(mask: np.ndarray) -> bool:
    """Peel off neurons without incoming edges (Kahn); a cycle leaves some that never free up."""
    remaining = np.ones(mask.shape[0], dtype=bool)
    while remaining.any():
        has_input = mask[:, remaining].any(axis=1)
        roots = remaining & ~has_input
        if not roots.any():
            return False
        remaining &= ~roots
    return True


# ------------------------------------------------------------------ input checks
def _checked(cov: np.ndarray) -> np.ndarray:
    """A symmetric positive definite float matrix, or a ComplexityError that says what is wrong."""
    c = np.asarray(cov, dtype=float)
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ComplexityError(f"covariance must be a square matrix, got shape {c.shape}")
    if c.shape[0] == 0:
        raise ComplexityError("covariance is empty; a system needs at least one neuron")
    if not np.all(np.isfinite(c)):
        raise ComplexityError("covariance contains NaN or infinite entries")
    scale = float(np.max(np.abs(c)))
    asym = float(np.max(np.abs(c - c.T)))
    if asym > 1e-9 * scale:
        raise ComplexityError(
            f"covariance is not symmetric (largest |C - C^T| = {asym:.3g}); pass a covariance matrix, "
            "e.g. from covariance_from_connections"
        )
    c = (c + c.T) / 2.0
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        low = float(np.min(np.linalg.eigvalsh(c)))  # may come out positive where Cholesky failed: float64 limits
        raise ComplexityError(
            f"covariance is not positive definite to float64 precision (smallest eigenvalue computed as {low:.3g}, "
            f"largest entry {scale:.3g}); "
            "entropy needs |COV| > 0. A perfectly redundant or constant neuron causes this (remove it or add "
            "independent noise), and so does a covariance spanning more orders of magnitude than float64 resolves "
            "(e.g. a very large connection weight: use a smaller one)"
        ) from None
    return c


def _correlation(c: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.diag(c))
    r = c / np.outer(d, d)
    np.fill_diagonal(r, 1.0)
    return r


def _logdet(c: np.ndarray) -> float:
    sign, value = np.linalg.slogdet(c)
    if sign <= 0 or not math.isfinite(value):
        raise ComplexityError("covariance is numerically singular; use a smaller connection weight")
    return float(value)


# ------------------------------------------------------------------ entropy, integration
def entropy(cov: np.ndarray) -> float:
    """H(X) = ln((2 pi e)^n |COV|) / 2 of a Gaussian with covariance ``cov``, in nats."""
    c = _checked(cov)
    return 0.5 * (c.shape[0] * math.log(_TWO_PI_E) + _logdet(c))


def integration(cov: np.ndarray) -> float:
    """I(X) = sum_i H(x_i) - H(X) (equation 2), in nats; 0 exactly when components are independent."""
    c = _checked(cov)
    return max(0.0, -0.5 * _logdet(_correlation(c)))


def mean_subset_integrations(cov: np.ndarray) -> np.ndarray:
    """Exact <I(X_j^k)> for k = 1..n (element k-1), averaged over all C(n, k) subsets, in nats."""
    r = _correlation(_checked(cov))
    n = r.shape[0]
    _refuse_large_exact(n)
    sums = _logdet_sums(r)
    counts = np.array([math.comb(n, k) for k in range(n + 1)], dtype=float)
    return -0.5 * sums[1:] / counts[1:]


# ------------------------------------------------------------------ neural complexity
def neural_complexity(
    cov: np.ndarray,
    method: Method = "exact",
    *,
    samples: int = DEFAULT_SAMPLES,
    seed: SeedLike = 0,
    progress: Callable[[int, int], None] | None = None,
) -> ComplexityEstimate:
    """C_N(X) (equation 3) in nats, as a :class:`ComplexityEstimate` (a float with ``stderr``).

    ``"exact"`` averages over all subsets; ``"sampled"`` draws ``samples`` uniform random
    subsets per size k from ``seed`` (sizes with at most ``samples`` subsets are done exactly)
    and reports the standard error; ``"auto"`` is exact up to AUTO_EXACT_MAX_N neurons.
    ``progress(done, total)`` is called after each subset size of the sampled method (a large
    network takes minutes: 207 neurons about 90 s).
    """
    r = _correlation(_checked(cov))
    n = r.shape[0]
    if method == "auto":
        method = "exact" if n <= AUTO_EXACT_MAX_N else "sampled"
    if method == "exact":
        _refuse_large_exact(n)
        sums = _logdet_sums(r)
        ks = np.arange(n + 1)
        counts = np.array([math.comb(n, k) for k in ks], dtype=float)
        full = sums[n]
        value = 0.5 * float(np.sum(sums[1:] / counts[1:] - ks[1:] / n * full))
        return ComplexityEstimate(max(value, 0.0), 0.0, "exact", None)
    if method == "sampled":
        value, stderr = _sampled(r, samples, seed, progress)
        return ComplexityEstimate(value, stderr, "sampled", samples)
    raise ComplexityError(f"unknown method {method!r}; use 'exact', 'sampled' or 'auto'")


def network_complexity(
    network: Network,
    weight: float = DEFAULT_WEIGHT,
    method: Method = "auto",
    *,
    samples: int = DEFAULT_SAMPLES,
    seed: SeedLike = 0,
) -> ComplexityEstimate:
    """C_N over all neurons of ``network`` with every enabled connection set to ``weight``.

    Trained weights are ignored on purpose (the paper sets them to one constant), so C_N
    depends on the topology only.
    """
    cov = trusted_covariance(network.adjacency(), weight)
    return neural_complexity(cov, method, samples=samples, seed=seed)


def trusted_covariance(adjacency: np.ndarray, weight: float) -> np.ndarray:
    """:func:`covariance_from_connections`, refused where float64 cannot give a trustworthy C_N of it."""
    cov = covariance_from_connections(adjacency, weight)
    if _is_acyclic(np.asarray(adjacency) != 0):
        # Feed-forward: |COV| = 1 exactly, so ln|R| = -sum ln COV_ii; a float64 log-determinant that
        # disagrees means the covariance is too ill-conditioned for a trustworthy C_N.
        exact = -float(np.sum(np.log(np.diag(cov))))
        got = _logdet(_correlation(_checked(cov)))
        if abs(got - exact) > 1e-8 * max(1.0, abs(exact)):
            raise ComplexityError(
                f"at weight {weight:g} this network's covariance is too ill-conditioned for float64 "
                f"(ln|R| = {got:.10g}, should be {exact:.10g}); C_N would be inaccurate: use a smaller weight"
            )
    return cov


def _refuse_large_exact(n: int) -> None:
    if n > EXACT_MAX_N:
        raise ComplexityError(
            f"exact neural complexity of {n} neurons needs 2^{n} subsets; the exact limit is {EXACT_MAX_N}. "
            "Use the sampled method (method='sampled' or 'auto' in Python, `--method sampled` on the command line)."
        )


# ------------------------------------------------------------------ exact enumeration
def _logdet_sums(r: np.ndarray) -> np.ndarray:
    """``sums[k]`` = sum over every k-subset S of ln|R_S|, k = 0..n, without a loop over subsets."""
    n = r.shape[0]
    sums = np.zeros(n + 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        _enumerate(r[None].copy(), np.zeros(1), np.zeros(1, dtype=np.int64), sums)
    if not np.all(np.isfinite(sums)):
        raise ComplexityError(
            "covariance is numerically singular (a Schur-complement pivot is not positive); "
            "use a smaller connection weight"
        )
    return sums


def _group_entries(h: int) -> int:
    """Float64 entries the grouped enumeration of h free indices holds at once (for the budget)."""
    return sum((1 << j) * (h - 1 - j) ** 2 for j in range(h)) + (1 << h)


def _enumerate(base: np.ndarray, ld: np.ndarray, size: np.ndarray, sums: np.ndarray) -> None:
    """Add ``ld + ln|base_T|`` to ``sums[size + |T|]`` for every subset T of the free indices.

    ``base`` (B, h, h) holds, per batch member, the conditional covariance of the h free
    neurons given the neurons already chosen (whose log-determinant is ``ld``). Choosing
    neuron j multiplies the determinant by the pivot base[j, j] and leaves the Schur
    complement base - base[:, j] base[j, :] / base[j, j] for the rest. Subsets are grouped by
    their largest element m: all members of a group carry a matrix over the indices > m of
    the same shape, so each (group, next index) step is one batched numpy operation.
    """
    b, h, _ = base.shape
    if h > 1 and b * _group_entries(h) > _ENUM_BUDGET:
        # Too big for one pass: split on the first free neuron (left out / taken) and recurse.
        _enumerate(base[:, 1:, 1:], ld, size, sums)
        piv = base[:, 0, 0]
        col = base[:, 1:, 0]
        child = base[:, 1:, 1:] - col[:, :, None] * (col[:, None, :] / piv[:, None, None])
        _enumerate(child, ld + np.log(piv), size + 1, sums)
        return
    sums += np.bincount(size, weights=ld, minlength=sums.size)  # the empty subset T
    # groups[g] = (matrices over the indices >= g, log-dets, sizes): the subsets whose largest
    # element is g - 1; groups[0] is the empty subset, whose matrix covers every index.
    groups: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = [(base, ld, size)]
    for j in range(h):
        mats, lds, sizes = [], [], []
        for g, (mat, gld, gsize) in enumerate(groups):
            local = j - g  # position of index j in a matrix over the indices >= g
            piv = mat[:, local, local]
            lds.append(gld + np.log(piv))
            sizes.append(gsize + 1)
            if j < h - 1:
                col = mat[:, local + 1 :, local]
                mats.append(mat[:, local + 1 :, local + 1 :] - col[:, :, None] * (col[:, None, :] / piv[:, None, None]))
        new_ld = np.concatenate(lds)
        new_size = np.concatenate(sizes)
        sums += np.bincount(new_size, weights=new_ld, minlength=sums.size)
        if j < h - 1:
            groups.append((np.concatenate(mats), new_ld, new_size))


# ------------------------------------------------------------------ sampled estimate
def _sampled(r: np.ndarray, samples: int, seed: SeedLike,
             progress: Callable[[int, int], None] | None = None) -> tuple[float, float]:
    """C_N from ``samples`` random subsets per size; returns (estimate, standard error).

    Each size k contributes (<ln|R_S|>_k - (k/n) ln|R|) / 2; sizes are sampled independently,
    so the variances of their means add. Sizes with at most ``samples`` subsets are exact.
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise ComplexityError(f"samples must be an integer >= 2 (subsets drawn per size), got {samples!r}")
    try:
        seq = as_seed_sequence(seed)
    except TypeError as exc:
        raise ComplexityError(str(exc)) from None
    rng = np.random.default_rng(seq)
    n = r.shape[0]
    full = _logdet(r)
    value = -0.5 * full / n  # k = 1: single neurons have ln|R_S| = 0; the k = n term is exactly 0
    variance = 0.0
    for k in range(2, n):
        total = math.comb(n, k)
        if total <= samples:
            idx = np.array(list(combinations(range(n), k)), dtype=np.intp)
            lds = _subset_logdets(r, idx)
            value += 0.5 * (float(lds.mean()) - k / n * full)
        else:
            idx = np.argsort(rng.random((int(samples), n)), axis=1)[:, :k]
            lds = _subset_logdets(r, idx)
            value += 0.5 * (float(lds.mean()) - k / n * full)
            variance += 0.25 * float(lds.var(ddof=1)) / samples
        if progress is not None:
            progress(k - 1, n - 2)
    return value + 0.0, math.sqrt(variance)


def _subset_logdets(r: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """ln|R_S| for each row S of ``idx`` (m, k): batched Cholesky on chunks of gathered submatrices."""
    m, k = idx.shape
    out = np.empty(m)
    step = max(1, _SAMPLE_CHUNK // (k * k))
    for start in range(0, m, step):
        block = idx[start : start + step]
        sub = r[block[:, :, None], block[:, None, :]]
        try:
            chol = np.linalg.cholesky(sub)
        except np.linalg.LinAlgError:
            raise ComplexityError(
                "a subset covariance is numerically singular; use a smaller connection weight"
            ) from None
        out[start : start + step] = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    return out
