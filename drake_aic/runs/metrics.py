"""Performance figures of a run, measured on the true joint positions q.

All functions take ``t`` (N), ``q`` and ``target`` (n×N) sampled every control
step. The target may be piecewise constant; overshoot and settling time are
then measured per segment (from one target switch to the next) and the worst
is reported.
"""

import numpy as np

SETTLING_BAND = 0.02  # 2 % of the step size
MIN_STEP = 1e-3  # steps smaller than this (rad or m) are ignored for overshoot / settling


def mae(q, target) -> float:
    """Mean over time steps and joints of |μ_d − q| (the paper's MAE, on the true q)."""
    return float(np.mean(np.abs(target - q)))


def _segments(target):
    """Index ranges [start, stop) over which the target is constant."""
    change = np.flatnonzero(np.any(np.diff(target, axis=1) != 0, axis=0)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [target.shape[1]]])
    return list(zip(starts, stops))


def _per_segment_joint(t, q, target):
    for start, stop in _segments(target):
        for j in range(q.shape[0]):
            goal = target[j, start]
            step = goal - q[j, start]
            if abs(step) < MIN_STEP:
                continue
            yield j, t[start:stop], q[j, start:stop], goal, step


def overshoot(t, q, target) -> float:
    """Largest excursion past the goal, as a fraction of the step (0 = none)."""
    worst = 0.0
    for _, _, qs, goal, step in _per_segment_joint(t, q, target):
        worst = max(worst, float(np.max((qs - goal) * np.sign(step)) / abs(step)))
    return worst


def overshoot_rad(t, q, target) -> float:
    """Largest excursion past the goal in the units of q (rad or m), over the same steps
    as :func:`overshoot` (a step of a few mrad makes the fraction large, not this)."""
    worst = 0.0
    for _, _, qs, goal, step in _per_segment_joint(t, q, target):
        worst = max(worst, float(np.max((qs - goal) * np.sign(step))))
    return worst


def settling_time(t, q, target, band=SETTLING_BAND) -> float:
    """Time after each target switch until |q − μ_d| stays within ``band``·|step|; worst over
    joints and segments. ``inf`` if some joint never settles before its segment ends."""
    worst = 0.0
    for _, ts, qs, goal, step in _per_segment_joint(t, q, target):
        outside = np.flatnonzero(np.abs(qs - goal) > band * abs(step))
        if len(outside) == 0:
            continue
        last = outside[-1]
        if last == len(qs) - 1:
            return float("inf")
        worst = max(worst, float(ts[last + 1] - ts[0]))
    return worst


def final_error(q, target) -> float:
    """max over joints of |μ_d − q| at the last sample."""
    return float(np.max(np.abs(target[:, -1] - q[:, -1])))


def summarize(t, q, target, unit: str = "rad") -> dict:
    """The run's metrics; the overshoot in q's units is ``overshoot_<unit>`` (``overshoot_rad``
    for the Panda's revolute joints, ``overshoot_m`` for the mass-spring-damper's slider)."""
    return {
        "mae": mae(q, target),
        "overshoot": overshoot(t, q, target),
        f"overshoot_{unit}": overshoot_rad(t, q, target),
        "settling_time": settling_time(t, q, target),
        "final_error": final_error(q, target),
    }
