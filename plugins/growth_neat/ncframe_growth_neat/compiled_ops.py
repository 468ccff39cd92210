"""The per-gene loops of NEAT's operators, compiled with numba (``ncframe.jit.kernel``).

Why: a generation of 150 XOR genomes takes about a millisecond, and most of it was numpy's
per-call overhead on arrays of a few hundred genes. The kernels take their random numbers as
arrays, drawn beforehand by the run's ``numpy.random.Generator`` (handing the Generator itself to
a kernel costs more than most kernels take) in exactly the order the numpy code drew them, so
every run is bit-identical to the one before they were compiled.
Whatever changes Python-side state (the innovation registry, matrix growth) stays in
:mod:`.genome`; a kernel only decides and fills arrays.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from ncframe.jit import kernel


def metered(rng: np.random.Generator, supply: int, use: Callable[[np.ndarray], tuple]) -> Any:
    """``use(draws)`` on ``supply`` uniform numbers of ``rng``, a kernel call returning a tuple whose last
    item says how many of ``draws`` it took (in order). Afterwards ``rng`` has drawn exactly those, so a
    kernel whose draws depend on what it finds leaves the stream as a loop of ``rng.random()`` calls
    would. Returns the other items (one alone as itself)."""
    state = rng.bit_generator.state
    try:
        *result, used = use(rng.random(supply))
    finally:  # an exception leaves the generator as it was
        rng.bit_generator.state = state
    if not 0 <= used <= supply:  # numba does not check bounds: a kernel that read past its supply is a bug
        raise RuntimeError(f"a kernel took {used} random numbers from a supply of {supply}")
    rng.random(used)
    return result[0] if len(result) == 1 else tuple(result)


@kernel
def choose_connections(present, rows, count, source, target, n_in, n_fixed, next_node, attempts, weight_range,
                       draws):
    """For genomes ``rows`` one after another: the new connection of each (``attempts`` random pairs).

    A pair ``s -> t`` is valid when ``s != t``, the genome has no gene ``s -> t`` yet and (unless ``s``
    is an input, into which nothing ever connects) ``t`` does not reach ``s``, which would close a
    cycle. Sources are inputs, hidden neurons (ids in order), outputs; targets hidden neurons and
    outputs. ``draws`` are uniform numbers in [0, 1), ``rows.size * (2 * attempts + 1)`` of them: each
    genome takes its ``(attempts, 2)`` pairs and, on success, one more for the weight (uniform in
    ``+-weight_range``), as consecutive ``Generator.random`` / ``uniform`` calls would. Returns
    ``(k, source, target, weight)`` of the genomes ``rows[k]`` that got one, and how many draws were used.
    """
    n_rows = rows.size
    got = np.empty(n_rows, dtype=np.int64)
    new_source = np.empty(n_rows, dtype=np.int64)
    new_target = np.empty(n_rows, dtype=np.int64)
    new_weight = np.empty(n_rows)
    genes_from = np.empty(count, dtype=np.int64)
    genes_to = np.empty(count, dtype=np.int64)
    stamp = np.zeros(next_node, dtype=np.int64)  # stamp[node] == mark: seen in this genome / this search
    mark = 0
    stack = np.empty(next_node, dtype=np.int64)
    hidden = np.empty(2 * count, dtype=np.int64)
    added = used = 0
    for k in range(n_rows):
        i = rows[k]
        g = 0
        n_hidden = 0
        mark += 1
        for c in range(count):
            if present[i, c]:
                genes_from[g], genes_to[g] = source[c], target[c]
                g += 1
                for node in (source[c], target[c]):
                    if node >= n_fixed and stamp[node] != mark:
                        stamp[node] = mark
                        hidden[n_hidden] = node
                        n_hidden += 1
        hidden[:n_hidden].sort()
        n_from, n_to = n_fixed + n_hidden, n_hidden + n_fixed - n_in
        pairs = used
        used += 2 * attempts
        for a in range(attempts):
            f = int(draws[pairs + 2 * a] * n_from)  # inputs, hidden, outputs
            s = f if f < n_in else (hidden[f - n_in] if f < n_in + n_hidden else f - n_hidden)
            q = int(draws[pairs + 2 * a + 1] * n_to)  # hidden, outputs
            t = hidden[q] if q < n_hidden else n_in + q - n_hidden
            if s == t:
                continue
            exists = False
            for e in range(g):
                if genes_from[e] == s and genes_to[e] == t:
                    exists = True
                    break
            if exists:
                continue
            if s >= n_in:  # depth-first search t -> ... -> s along the genome's genes
                mark += 1
                stamp[t] = mark
                stack[0] = t
                top = 1
                cycle = False
                while top and not cycle:
                    top -= 1
                    node = stack[top]
                    if node == s:
                        cycle = True
                        break
                    for e in range(g):
                        if genes_from[e] == node and stamp[genes_to[e]] != mark:
                            stamp[genes_to[e]] = mark
                            stack[top] = genes_to[e]
                            top += 1
                if cycle:
                    continue
            got[added], new_source[added], new_target[added] = k, s, t
            new_weight[added] = -weight_range + (weight_range - -weight_range) * draws[used]  # Generator.uniform
            used += 1
            added += 1
            break
    return got[:added], new_source[:added], new_target[:added], new_weight[:added], used


@kernel
def count_genes(present, rows, count):
    """How many genes genomes ``rows`` carry (two random draws each, in :func:`perturb_weights`)."""
    n = 0
    for k in range(rows.size):
        for c in range(count):
            if present[rows[k], c]:
                n += 1
    return n


@kernel
def perturb_weights(present, weight, rows, count, choice, u, perturb, power, replace_range, bound):
    """The paper's weight mutation of genomes ``rows``, in place, gene by gene (rows, then columns):
    perturbed by ``power * u`` where ``choice < perturb``, else replaced by ``replace_range * u``, then
    clipped to ``+-bound``; ``choice`` uniform in [0, 1) and ``u`` in [-1, 1), one of each per gene."""
    j = 0
    for k in range(rows.size):
        i = rows[k]
        for c in range(count):
            if present[i, c]:
                new = weight[i, c] + power * u[j] if choice[j] < perturb else replace_range * u[j]
                weight[i, c] = min(max(new, -bound), bound)
                j += 1


@kernel
def count_matching(child_present, present, other, count):
    """How many genes children ``k`` share with genomes ``other[k]`` (one draw each in :func:`cross_genes`)."""
    n = 0
    for k in range(other.size):
        for c in range(count):
            if child_present[k, c] and present[other[k], c]:
                n += 1
    return n


@kernel
def cross_genes(child_present, child_weight, child_enabled, present, weight, enabled, fitter, other, count, average,
                from_other, reference_disabling):
    """The matching genes of children ``k`` (copies of genomes ``fitter[k]``) and genomes ``other[k]``, in place.

    Each matching gene (children in order, then columns) takes its weight from ``other`` where its
    ``from_other`` draw is below 1/2, or the two parents' mean where ``average[k]``. With
    ``reference_disabling`` a gene copied from ``other`` takes its enabled flag too. Returns the
    matching genes disabled in a parent, as ``(children, columns, averaged)``: :func:`disable_genes`
    decides their flags.
    """
    n = from_other.size
    rows = np.empty(n, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    mean = np.empty(n, dtype=np.bool_)
    j = 0
    d = 0
    for k in range(fitter.size):
        mother, father = fitter[k], other[k]
        for c in range(count):
            if child_present[k, c] and present[father, c]:
                if from_other[j] < 0.5:
                    child_weight[k, c] = weight[father, c]
                    if reference_disabling:
                        child_enabled[k, c] = enabled[father, c]
                if average[k]:
                    child_weight[k, c] = 0.5 * (weight[mother, c] + weight[father, c])
                if not (enabled[mother, c] and enabled[father, c]):
                    rows[d], cols[d], mean[d] = k, c, average[k]
                    d += 1
                j += 1
    return rows[:d], cols[:d], mean[:d]


@kernel
def disable_genes(child_enabled, rows, cols, mean, stays, disabled_stays_disabled, reference_disabling):
    """A gene disabled in either parent is disabled in the child where its ``stays`` draw is below
    ``disabled_stays_disabled`` (the paper's 0.75); ``reference_disabling``: a copied gene also keeps
    its parent's flag unless averaged."""
    for e in range(rows.size):
        on = not (stays[e] < disabled_stays_disabled)
        if reference_disabling:
            on = on and (child_enabled[rows[e], cols[e]] or mean[e])
        child_enabled[rows[e], cols[e]] = on


@kernel
def older_link(present, enabled, from_bias, draws, used):
    """The link a small genome splits in NEAT's original code (``Genome::mutate_add_node`` before its
    7/2/01 switch to a uniform choice), for one genome's gene rows: from the oldest enabled non-bias gene,
    move on to the next gene while a draw falls below 0.3 (and past any bias gene, a draw spent), so the
    old links are split most; landing on a disabled gene (or past the last) splits nothing. Draws from
    ``draws[used:]``; returns ``(column or -1, used)``."""
    n = present.size
    genes = np.empty(n, dtype=np.int64)
    g = 0
    for c in range(n):
        if present[c]:
            genes[g] = c
            g += 1
    p = -1
    for q in range(g):
        if enabled[genes[q]] and not from_bias[genes[q]]:
            p = q
            break
    if p < 0:
        return -1, used
    while p < g:
        d = draws[used]
        used += 1
        if not (d < 0.3 or from_bias[genes[p]]):
            break
        p += 1
    return (genes[p] if p < g and enabled[genes[p]] else -1), used


@kernel
def choose_splits(present, enabled, rows, count, from_bias, older_below, draws):
    """The connection each genome ``rows[k]`` splits (``ok[k]`` false: none): a uniform choice among its
    enabled genes not from a bias input (the largest of ``rows.size * count`` uniform keys, ``draws`` in
    row order); a genome of fewer than ``older_below`` genes chooses by :func:`older_link` instead, from
    the draws that follow, in order. Returns ``(columns, ok, draws used)``."""
    n_rows = rows.size
    old = np.zeros(n_rows, dtype=np.int64)
    ok = np.zeros(n_rows, dtype=np.bool_)
    for k in range(n_rows):
        best = -1.0
        for c in range(count):
            key = draws[k * count + c] if enabled[rows[k], c] and not from_bias[c] else -1.0
            if key > best:
                best, old[k] = key, c
        ok[k] = best >= 0.0
    used = n_rows * count
    if older_below:
        for k in range(n_rows):
            genes = 0
            for c in range(count):
                if present[rows[k], c]:
                    genes += 1
            if genes < older_below:
                column, used = older_link(present[rows[k], :count], enabled[rows[k], :count], from_bias, draws, used)
                old[k], ok[k] = max(column, 0), column >= 0
    return old, ok, used


@kernel
def identical_pairs(present, weight, a, b, count):
    """``same[k]``: genomes ``a[k]`` and ``b[k]`` carry the same genes with the same weights."""
    same = np.empty(a.size, dtype=np.bool_)
    for k in range(a.size):
        i, j = a[k], b[k]
        same[k] = True
        if i == j:
            continue
        for c in range(count):
            if present[i, c] != present[j, c] or (present[i, c] and weight[i, c] != weight[j, c]):
                same[k] = False
                break
    return same
