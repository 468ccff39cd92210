"""The evaluator's per-control-step bookkeeping, compiled with numba: one pass over the running cars.

Why compiled: on a population of 25, every numpy operation costs 1-5 microseconds of call
overhead whatever it computes, and a control step needs some sixty of them (poses, sections,
end rules, three range sensors, noise, commands, floor drag): about 200 microseconds against
the 400-750 microseconds of physics they steer (two threads, one), all of it serial while the physics threads
wait. One compiled loop over the cars does the same arithmetic in a few microseconds.

Every formula is written in the order of the numpy code it replaced. The floor drag's ``tanh``
is the C library's (numpy's vectorised ``tanh`` picks its loop by CPU and can round another way
on another machine). ``error_model="numpy"``: a division by zero gives an infinity (a car
heading exactly along an axis), as in numpy, instead of raising.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import kernel
from . import rules as _rules

#: Columns of the per-car pose table written by :func:`sense` and read by :func:`command`.
X, Y, COS, SIN = range(4)
#: The termination codes, passed to the kernels as an argument: numba's on-disk cache notices
#: changes to this file only, so every constant that lives in another module (these codes,
#: the track's scale) comes in through the arguments. The positions below are this file's.
CODES = (_rules.RUNNING, _rules.FINISHED, _rules.TIMEOUT, _rules.TOO_SLOW, _rules.ROLLED_OVER,
         _rules.INVALID_OUTPUT, _rules.UNSTABLE)
_RUNNING, _FINISHED, _TIMEOUT, _TOO_SLOW, _ROLLED_OVER, _INVALID_OUTPUT, _UNSTABLE = range(7)


_compiled = kernel(error_model="numpy")


@_compiled
def _fmin(a, b):
    """``np.fmin``: the smaller, ignoring a NaN."""
    if a != a:
        return b
    if b != b:
        return a
    return a if a <= b else b


@_compiled
def _fmax(a, b):
    """``np.fmax``: the larger, ignoring a NaN."""
    if a != a:
        return b
    if b != b:
        return a
    return a if a >= b else b


@_compiled
def _cell(x, y, grid):
    """Flat index of the grid cell of a point (clamped to the grid, as ``TrackGrid.flat_index``)."""
    ox, oy, inv, mx, my, stride = grid
    cx = (x - ox) * inv
    cy = (y - oy) * inv
    if not (math.isfinite(cx) and math.isfinite(cy)):
        return 0  # a corner of the padding: off the track
    cx = cx if cx > 0.0 else 0.0
    cy = cy if cy > 0.0 else 0.0
    cx = cx if cx < mx else mx
    cy = cy if cy < my else my
    return int(cx) * stride + int(cy)


@_compiled
def _ray(px, py, ix, iy, box_lo, box_hi, cap):
    """Range along a ray of inverse direction (ix, iy) to the nearest crossing of either edge rectangle.

    Slab method (``sensors.RaySensors``): inside a rectangle the ray leaves it at the exit
    distance, outside it enters at the entry distance, if it meets it at all.
    """
    best = np.inf
    for b in range(box_lo.shape[0]):
        t1x = (box_lo[b, 0] - px) * ix
        t1y = (box_lo[b, 1] - py) * iy
        t2x = (box_hi[b, 0] - px) * ix
        t2y = (box_hi[b, 1] - py) * iy
        near = _fmax(_fmin(t1x, t2x), _fmin(t1y, t2y))
        far = _fmin(_fmax(t1x, t2x), _fmax(t1y, t2y))
        if near > 0:
            hit = near if near <= far else np.inf
        else:
            hit = far if far > 0 else np.inf
        best = min(best, hit)
    return min(best, cap)


@_compiled
def _rays(x, y, c, s, box_lo, box_hi, max_range):
    """(front, left, right) ranges of a car at (x, y) with unit heading (c, s), each capped at its range."""
    ic, is_ = 1.0 / c, 1.0 / s  # inverse directions: front (c, s), left (-s, c), right (s, -c)
    return (_ray(x, y, ic, is_, box_lo, box_hi, max_range[0]),
            _ray(x, y, -is_, ic, box_lo, box_hi, max_range[1]),
            _ray(x, y, is_, -ic, box_lo, box_hi, max_range[2]))


@_compiled
def ray_ranges(xy, heading, box_lo, box_hi, max_range, out):
    """Ranges (k, 3) of cars at ``xy`` with unit headings (cos, sin), for ``RaySensors.ranges``."""
    for i in range(xy.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _rays(xy[i, 0], xy[i, 1], heading[i, 0], heading[i, 1],
                                                box_lo, box_hi, max_range)


@_compiled
def sense(step, t, dt, final, qpos, qvel, warnings, warn0, ids, n_run, reason, entries, last_entry,
          finish_time, current, nxt, prev_sec, prev_x, pose, cell, rules, grid, section_flat,
          box_lo, box_hi, max_range, obs_scale, steer_q, noise, k, amp, obs, rec, recording, codes):
    """Count sections, end the episodes that are over, and write the survivors' observations.

    For every running car ``ids[:n_run]``, in this order (as the numpy evaluator did for the
    whole batch): pose from the quaternion; a section counts only if it is the next one (or the
    one after, when the car passed "next" between two samples); the lap goal ends the episode
    with an interpolated finish time; then instability, rollover, too slow, the time limit.
    Survivors are compacted to the front of ``ids`` in order and get their five noisy inputs in
    the same row of ``obs``. Returns the number still running.
    """
    goal, n_sec, too_slow, cos_tilt, scale = rules
    running, finished = codes[_RUNNING], codes[_FINISHED]
    inv_scale = 1.0 / scale
    keep = 0
    for j in range(n_run):
        i = ids[j]
        x = qpos[i, 0] * inv_scale
        y = qpos[i, 1] * inv_scale
        qw, qx, qy, qz = qpos[i, 3], qpos[i, 4], qpos[i, 5], qpos[i, 6]
        h0 = 1.0 - 2.0 * (qy * qy + qz * qz)
        h1 = 2.0 * (qx * qy + qw * qz)
        norm = 1.0 / (math.sqrt(h0 * h0 + h1 * h1) + 1e-12)
        c, s = h0 * norm, h1 * norm
        up = 1.0 - 2.0 * (qx * qx + qy * qy)
        if recording:
            rec[0, i, step] = t
            rec[1, i, step] = x
            rec[2, i, step] = y
            rec[3, i, step] = c  # heading as (cos, sin); the recorder takes the angle
            rec[4, i, step] = s
            rec[5, i, step] = qvel[i, 0] * c + qvel[i, 1] * s
            rec[6, i, step] = qpos[i, steer_q]
            rec[7, i, step] = current[i]
        # --- sections, in order only
        ci = _cell(x, y, grid)
        sec = section_flat[ci]
        nx = nxt[i]
        gain = 0
        if sec == nx:
            gain = 1
        elif sec == (nx + 1) % n_sec and prev_sec[i] == current[i]:
            gain = 2  # faster than a section per control period: it crossed "next" in between
        prev_sec[i] = sec
        if gain > 0:
            entries[i] += gain
            last_entry[i] = t
            current[i] = (current[i] + gain) % n_sec
            nxt[i] = (current[i] + 1) % n_sec
            if entries[i] >= goal:
                # interpolate the finish-line crossing (x = 0 on the bottom straight)
                x_now, x_before = qpos[i, 0] / scale, prev_x[i]
                frac = (0.0 - x_before) / (x_now - x_before + 1e-12) if x_now > x_before else 1.0
                frac = min(max(frac, 0.0), 1.0)
                finish_time[i] = t - dt + frac * dt if step > 0 else t
                reason[i] = finished
        # --- the other ends of the episode
        if reason[i] == running:
            bad = False
            for m in range(qpos.shape[1]):
                bad |= not math.isfinite(qpos[i, m])
            for m in range(qvel.shape[1]):
                bad |= not math.isfinite(qvel[i, m])
            warned = 0
            for m in range(warnings.shape[1]):
                warned += warnings[i, m]
            if bad or warned > warn0[i]:
                reason[i] = codes[_UNSTABLE]  # MuJoCo reset this simulation, or its state blew up
            elif up < cos_tilt:
                reason[i] = codes[_ROLLED_OVER]
            elif t - last_entry[i] > too_slow:
                reason[i] = codes[_TOO_SLOW]
            elif final:
                reason[i] = codes[_TIMEOUT]
        if reason[i] != running:
            continue
        # --- a survivor: pose for the command pass, and its five inputs
        row = keep
        ids[row] = i
        keep += 1
        prev_x[i] = x
        pose[i, X], pose[i, Y], pose[i, COS], pose[i, SIN] = x, y, c, s
        cell[i] = ci
        front, left, right = _rays(x, y, c, s, box_lo, box_hi, max_range)
        obs[row, 0] = front * (1.0 / max_range[0])
        obs[row, 1] = left * (1.0 / max_range[1])
        obs[row, 2] = right * (1.0 / max_range[2])
        obs[row, 3] = (qvel[i, 0] * c + qvel[i, 1] * s) * obs_scale[0]
        obs[row, 4] = qpos[i, steer_q] * obs_scale[1]
        if amp > 0:
            for m in range(5):
                obs[row, m] = obs[row, m] + amp * noise[i, k, m]
    return keep


@_compiled
def command(out, ids, n_run, reason, noise, k, amp, out_scale, ctrl, qvel, pose, cell, dragging,
            margin_flat, reach, section_flat, grid, wheel_xy, drag_ids, drag_off, drag_speed, codes):
    """Apply the policy's outputs: invalid ones end their episode, the rest become noisy, clipped commands.

    Also finds the cars whose floor drag must be written (a wheel off the track now, or one was
    last step): their ids, which wheels are off and their ground speed go to ``drag_*`` for
    :func:`apply_drag`. Survivors are compacted in ``ids`` as in
    :func:`sense`. Returns (cars still running, cars whose drag must be written).
    """
    keep = 0
    n_drag = 0
    for j in range(n_run):
        i = ids[j]
        o0, o1 = out[j, 0], out[j, 1]
        if not (math.isfinite(o0) and math.isfinite(o1)):
            reason[i] = codes[_INVALID_OUTPUT]
            continue
        ids[keep] = i
        keep += 1
        if amp > 0:
            o0 = o0 + amp * noise[i, k, 5]
            o1 = o1 + amp * noise[i, k, 6]
        ctrl[i, 0] = min(max(o0, -1.0), 1.0) * out_scale[0]
        ctrl[i, 1] = min(max(o1, -1.0), 1.0) * out_scale[1]
        # floor drag: a wheel can be off only if the car's centre is this close to an edge
        if margin_flat[cell[i]] < reach or dragging[i]:
            x, y, c, s = pose[i, X], pose[i, Y], pose[i, COS], pose[i, SIN]
            any_off = False
            for w in range(3):
                wx = x + c * wheel_xy[w, 0] - s * wheel_xy[w, 1]
                wy = y + s * wheel_xy[w, 0] + c * wheel_xy[w, 1]
                off = section_flat[_cell(wx, wy, grid)] < 0
                drag_off[n_drag, w] = 1.0 if off else 0.0
                any_off |= off
            if any_off or dragging[i]:
                vx, vy = qvel[i, 0], qvel[i, 1]
                drag_ids[n_drag] = i
                drag_speed[n_drag] = math.sqrt(vx * vx + vy * vy) + 1e-9
                n_drag += 1
            dragging[i] = any_off
    return keep, n_drag


@_compiled
def apply_drag(xfrc, qvel, wheel_bodies, drag_ids, drag_off, drag_speed, per_wheel, n_drag):
    """Write the floor's force on each wheel of the listed cars (zero on the wheels on the track).

    Rolling resistance, Coulomb-like, smoothed below 5 cm/s so that a car at rest feels none.
    """
    for d in range(n_drag):
        i = drag_ids[d]
        vx, vy = qvel[i, 0], qvel[i, 1]
        scale = per_wheel * math.tanh(drag_speed[d] / 0.05) / drag_speed[d]
        for w in range(3):
            f = -(drag_off[d, w] * scale)
            xfrc[i, wheel_bodies[w], 0] = f * vx
            xfrc[i, wheel_bodies[w], 1] = f * vy


@_compiled
def headings(sin, cos):
    """atan2(sin, cos) per recorded step, with the C library's ``atan2`` (as for the drag's ``tanh``)."""
    out = np.empty(sin.shape[0])
    for j in range(sin.shape[0]):
        out[j] = math.atan2(sin[j], cos[j])
    return out
