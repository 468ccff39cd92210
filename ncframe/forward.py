"""The forward pass of one topology for a population of parameter vectors, compiled with numba.

Why compiled: a simulator asks for the network's outputs once per control step for the whole
population; in numpy that is a handful of calls per layer (1-5 microseconds each on arrays of
25) and the batched products go through OpenBLAS. Why a fixed order: every neuron sums its
enabled incoming connections in connection order, then adds its bias, then applies the C
library's ``tanh`` -- no BLAS kernel and no numpy SIMD loop, both of which are chosen by CPU at
run time and can round another way on another machine (docs/output-schema.md, "Determinism").
"""

from __future__ import annotations

import math

from .jit import kernel

#: The activations the kernel computes, by network-format name; the logistic ones are
#: 0.5 (1 + tanh(gain x)) with gain 0.5 (1/(1+e^-x)) and 2.45 (NEAT's 1/(1+e^-4.9x)).
IDENTITY, TANH, LOGISTIC, RELU = range(4)
ACTIVATION_CODES = {"identity": IDENTITY, "tanh": TANH, "sigmoid": LOGISTIC, "neat_sigmoid": LOGISTIC, "relu": RELU}
LOGISTIC_GAINS = {"sigmoid": 0.5, "neat_sigmoid": 2.45}


@kernel
def forward(obs, rows, params, input_columns, output_columns, targets, first, sources, weights, biases,
            codes, gains, values, out):
    """``out[r, b] =`` the outputs of individual ``rows[r]`` on inputs ``obs[r, b]``.

    ``targets`` are the non-input neurons' columns in evaluation order (layer by layer);
    target ``t``'s incoming connections are ``first[t]:first[t + 1]`` of ``sources`` (their source
    columns) and ``weights`` (their parameter indices), its bias is parameter ``biases[t]`` and
    its activation ``codes[t]`` (gain ``gains[t]``). ``values`` is scratch, one slot per neuron.
    The numbers must be ``IDENTITY, TANH, LOGISTIC, RELU`` = 0, 1, 2, 3 (this file's constants).
    Returns -1, or the first position of ``rows`` outside the population (nothing is computed then:
    numba does not check indices); raises if the arrays' shapes disagree.
    """
    if obs.shape[0] != rows.shape[0] or out.shape[:2] != obs.shape[:2] or obs.shape[2] != input_columns.shape[0] \
            or out.shape[2] != output_columns.shape[0] or values.shape[0] <= targets.max():
        raise ValueError("forward: the shapes of obs, rows, out and values disagree")
    for r in range(rows.shape[0]):
        if rows[r] < 0 or rows[r] >= params.shape[0]:
            return r
    for r in range(rows.shape[0]):
        p = params[rows[r]]
        for b in range(obs.shape[1]):
            for i in range(input_columns.shape[0]):
                values[input_columns[i]] = obs[r, b, i]
            for t in range(targets.shape[0]):
                z = 0.0
                for c in range(first[t], first[t + 1]):
                    z += values[sources[c]] * p[weights[c]]
                z += p[biases[t]]
                code = codes[t]
                if code == 1:
                    z = math.tanh(z)
                elif code == 2:
                    z = (math.tanh(z * gains[t]) + 1.0) * 0.5
                elif code == 3 and z < 0.0:  # a NaN stays NaN, as np.maximum keeps it
                    z = 0.0
                values[targets[t]] = z
            for j in range(output_columns.shape[0]):
                out[r, b, j] = values[output_columns[j]]
    return -1
