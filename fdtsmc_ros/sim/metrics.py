"""Run metrics, with the paper's settling criterion: |x1| and |x3| within 0.02 to the end."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, cast

import numpy as np

from fdtsmc_ros.sim.simulate import Run

SETTLE_BAND = 0.02


@dataclass(frozen=True)
class Metrics:
    """One run's figures of merit, comparable across laws, gains and plants (and as JSON)."""

    settle_time_s: float | None
    peak_effort: float
    effort_tv_per_s: float
    overshoot: tuple[float, float]
    limit_cycle: tuple[float, float]
    final_state: tuple[float, float, float, float]
    converged: bool

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def settle_time(t: np.ndarray, x: np.ndarray, band: float = SETTLE_BAND) -> float | None:
    """First time after which |x1| and |x3| stay within band; None if the last sample is out."""
    outside = (np.abs(x[:, 0]) > band) | (np.abs(x[:, 2]) > band)
    if outside[-1]:
        return None
    idx = np.nonzero(outside)[0]
    return float(t[0]) if idx.size == 0 else float(t[idx[-1] + 1])


def overshoot(x: np.ndarray) -> float:
    """Largest excursion past zero, on the side opposite to where the state starts/first goes."""
    nz = np.nonzero(np.abs(x) > 1e-9)[0]
    if nz.size == 0:
        return 0.0
    first = np.sign(x[nz[0]])
    return float(max(0.0, np.max(-first * x)))


def limit_cycle(t: np.ndarray, x: np.ndarray, window: float = 10.0) -> tuple[float, float]:
    """Half peak-to-peak of x1 and x3 over the last ``window`` seconds."""
    tail = x[t >= t[-1] - window]
    return (float(np.ptp(tail[:, 0]) / 2.0), float(np.ptp(tail[:, 2]) / 2.0))


def metrics(run: Run, band: float = SETTLE_BAND) -> Metrics:
    duration = float(run.t[-1] - run.t[0]) or run.control_dt
    ts = settle_time(run.t, run.x, band)
    final = tuple(float(v) for v in run.x[-1])
    return Metrics(
        settle_time_s=ts,
        peak_effort=float(np.max(np.abs(run.u))),
        effort_tv_per_s=float(np.sum(np.abs(np.diff(run.u))) / duration),
        overshoot=(overshoot(run.x[:, 0]), overshoot(run.x[:, 2])),
        limit_cycle=limit_cycle(run.t, run.x),
        final_state=cast(tuple[float, float, float, float], final),  # a run's state has 4
        converged=ts is not None and bool(np.all(np.isfinite(run.x[-1]))),
    )


# --- the rig goal -----------------------------------------------------------------------

RIG_GOAL = {
    'pole_counts': 2.0,
    'cart_m': 0.03,
    'tv_per_s': 50.0,
    'window_s': 30.0,
    'fell_rad': 0.5,
    'track_m': 0.35,
}


def judged_window(length_s: float, window_s: float = RIG_GOAL['window_s']) -> float:
    """The tail a run is judged over: the goal's window, or the second half of a shorter run."""
    return min(window_s, 0.5 * length_s)


def within_rig_goal(
    pole_counts: Any, cart_m: Any, tv_per_s: Any, goal: dict[str, float] = RIG_GOAL
) -> Any:
    """Tight (rig_verdict's test, survival aside): each figure within its limit.

    Floats give a bool, arrays (the batch engine's, one per run) an array of them.
    """
    return (
        (pole_counts <= goal['pole_counts'])
        & (cart_m <= goal['cart_m'])
        & (tv_per_s <= goal['tv_per_s'])
    )


def rig_goal_ratio(res: Mapping[str, np.ndarray], goal: dict[str, float] = RIG_GOAL) -> np.ndarray:
    """Per run: the worst of rig_verdict's pole, cart and TV figures, each over its limit.

    One number for how far a run is from tight, comparable across runs and laws; whether
    the run survived is the caller's (the comparison counts a fall as inf, the family
    tuner as a cost of its own).
    """
    worst: np.ndarray = np.maximum.reduce(
        [
            res['pole_counts'] / goal['pole_counts'],
            res['cart_m'] / goal['cart_m'],
            res['tv_per_s'] / goal['tv_per_s'],
        ]
    )
    return worst


def rig_verdict(
    run: Run, pole_step: float, goal: dict[str, float] = RIG_GOAL
) -> dict[str, float | bool]:
    """Survived (never past fell_rad or the track), and tight over the last window_s.

    Tight: true pole within pole_counts counts, cart within cart_m, and sum |du| over the
    window divided by its length within tv_per_s. A run shorter than twice the window is
    judged over its second half.
    """
    t, x, u = run.t, run.x, run.u
    window = judged_window(float(t[-1] - t[0]), goal['window_s'])
    survived = bool(
        np.all(np.abs(x[:, 0]) <= goal['fell_rad']) and np.all(np.abs(x[:, 2]) <= goal['track_m'])
    )
    tail = t >= t[-1] - window - 1e-9
    pole = float(np.max(np.abs(x[tail, 0]))) / pole_step
    cart = float(np.max(np.abs(x[tail, 2])))
    ut = u[tail]
    tv = float(np.sum(np.abs(np.diff(ut)))) / window
    tight = survived and within_rig_goal(pole, cart, tv, goal)
    return {
        'survived': survived,
        'tight': bool(tight),
        'pole_counts': pole,
        'cart_m': cart,
        'tv_per_s': tv,
    }
