"""``fdtsmc hil``'s verdict: what the emulator's events and /diagnostics say about a run.

Pure functions over what the run collected (no rclpy, no processes), so that each threshold
is named once and tested on its own: the emulator's JSON events (``plant`` samples of the
true state at 100 Hz, ``state`` changes of each axis, ``fault`` injections), and the
bridge's /diagnostics as (t, level, message). All times are CLOCK_MONOTONIC.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import Any

from fdtsmc_ros.control.swing_up_modes import BALANCE, CATCH, MODE_CODE, MODES, SWING_UP
from fdtsmc_ros.model.encoder import TWO_PI, wrap_angle
from fdtsmc_ros.sim.metrics import RIG_GOAL, judged_window, within_rig_goal

ERROR = 2  # diagnostic_msgs/DiagnosticStatus.ERROR


@dataclass(frozen=True)
class Thresholds:
    """Every limit the verdict uses, by name (the tests and docs/guides/hil.md quote these)."""

    #: A fault must bring the motor axis to IDLE within this, s.
    fault_to_idle_s: float = 0.100
    #: Balanced: the pole never further than this from upright while armed, rad.
    pole_fallen_rad: float = 0.5
    #: After arming, the axis gets this long to report closed loop in the samples, s.
    closed_loop_grace_s: float = 0.05
    #: The summary's "last seconds": the window of the tight figures, s (at most the
    #: second half of the armed time), as core.metrics.rig_verdict judges.
    tail_s: float = RIG_GOAL['window_s']
    #: Tight (core.metrics.RIG_GOAL): the true pole within this many counts over the tail ...
    tight_pole_counts: float = RIG_GOAL['pole_counts']
    #: ... and the cart within this, m ...
    tight_cart_m: float = RIG_GOAL['cart_m']
    #: ... and the effort's total variation at most this, N/s (chattering).
    tight_effort_tv_n_per_s: float = RIG_GOAL['tv_per_s']
    #: Encoder counts per revolution of the pole (what a count is).
    pole_cpr: int = 500

    def goal(self) -> dict[str, float]:
        """The tight limits in RIG_GOAL's keys (sim.metrics.within_rig_goal judges them)."""
        return {
            'pole_counts': self.tight_pole_counts,
            'cart_m': self.tight_cart_m,
            'tv_per_s': self.tight_effort_tv_n_per_s,
        }


DEFAULT = Thresholds()


def plant_samples(events: Sequence[dict], t0: float, t1: float) -> list[tuple[float, float, float]]:
    """(t, cart m, pole rad from upright) of the true state between t0 and t1."""
    return [
        (ev['t'], ev['cart'], wrap_angle(ev['pole']))
        for ev in events
        if ev.get('event') == 'plant' and t0 <= ev['t'] <= t1
    ]


def armed_throughout(
    events: Sequence[dict],
    diags: Sequence[tuple[float, int, str]],
    t0: float,
    t1: float,
    th: Thresholds = DEFAULT,
) -> bool:
    """No ERROR on /diagnostics and the motor axis in closed loop from t0 to t1."""
    if any(lvl == ERROR and t0 < t < t1 for t, lvl, _ in diags):
        return False
    return all(
        ev['state'] == 'CLOSED_LOOP_CONTROL'
        for ev in events
        if ev.get('event') == 'plant' and t0 + th.closed_loop_grace_s <= ev['t'] < t1
    )


def balance(
    events: Sequence[dict],
    diags: Sequence[tuple[float, int, str]],
    t_arm: float,
    upto: float,
    th: Thresholds = DEFAULT,
) -> dict[str, Any]:
    """How well the pole was held from arming to ``upto`` (the end, or the fault)."""
    s: dict[str, Any] = {}
    armed = plant_samples(events, t_arm, upto)
    if armed:
        s['samples'] = len(armed)
        s['pole_max_abs_rad'] = max(abs(th_) for _, _, th_ in armed)
        s['pole_rms_rad'] = math.sqrt(sum(a * a for _, _, a in armed) / len(armed))
        s['cart_max_abs_m'] = max(abs(x) for _, x, _ in armed)
        last = [a for t, _, a in armed if t >= upto - 1.0]
        s['pole_last_s_max_abs_rad'] = max(abs(a) for a in last) if last else math.nan
        window = judged_window(upto - t_arm, th.tail_s)
        tail = [(x, a) for t, x, a in armed if t >= upto - window]
        if tail:
            count = TWO_PI / th.pole_cpr
            s['tail_s'] = window
            s['tail_pole_max_counts'] = max(abs(a) for _, a in tail) / count
            s['tail_cart_max_abs_m'] = max(abs(x) for x, _ in tail)
            tv = [
                (ev['t'], ev['force_tv'])
                for ev in events
                if ev.get('event') == 'plant'
                and 'force_tv' in ev
                and upto - window <= ev['t'] <= upto
            ]
            s['tail_effort_tv_n_per_s'] = (
                (tv[-1][1] - tv[0][1]) / (tv[-1][0] - tv[0][0]) if len(tv) > 1 else math.nan
            )
            s['tight'] = within_rig_goal(
                s['tail_pole_max_counts'],
                s['tail_cart_max_abs_m'],
                s['tail_effort_tv_n_per_s'],
                th.goal(),
            )
    s['balanced_s'] = upto - t_arm
    s['balanced'] = (
        bool(armed)
        and s['pole_max_abs_rad'] < th.pole_fallen_rad
        and armed_throughout(events, diags, t_arm, upto, th)
    )
    return s


def fault_handling(
    events: Sequence[dict],
    diags: Sequence[tuple[float, int, str]],
    fault_wall: float,
    th: Thresholds = DEFAULT,
) -> dict[str, Any]:
    """From the fault to the motor axis in IDLE at zero torque, and the bridge's reason."""
    s: dict[str, Any] = {}
    idle = [
        ev
        for ev in events
        if ev.get('event') == 'state'
        and ev.get('node') == 0
        and ev.get('to') == 'IDLE'
        and ev['t'] >= fault_wall - 0.5
    ]
    if idle:
        ev = idle[0]
        s['fault_to_idle_ms'] = (ev['t'] - fault_wall) * 1e3
        s['idle_error'] = ev['error']
        s['idle_torque_nm'] = ev['torque']
        s['idle_input_torque_nm'] = ev['input_torque']
    else:
        s['fault_to_idle_ms'] = math.inf
    reasons = [(t, m) for t, lvl, m in diags if lvl == ERROR and t >= fault_wall]
    if reasons:
        s['diagnostics_reason'] = reasons[0][1]
        s['fault_to_diagnostics_ms'] = (reasons[0][0] - fault_wall) * 1e3
    s['fault_handled'] = (
        s['fault_to_idle_ms'] < th.fault_to_idle_s * 1e3
        and bool(reasons)
        and s.get('idle_torque_nm', 1.0) == 0.0
    )
    return s


def faults_seen(diags: Sequence[tuple[float, int, str]], t_arm: float) -> list[str]:
    """Every distinct ERROR the bridge reported after arming."""
    return sorted({m for t, lvl, m in diags if lvl == ERROR and t >= t_arm})


def final_state(events: Sequence[dict]) -> dict[str, Any]:
    """The motor axis's last reported state and input torque."""
    states = [ev for ev in events if ev.get('event') == 'state' and ev.get('node') == 0]
    return {
        'drive_final_state': states[-1]['to'] if states else 'unknown',
        'drive_final_input_torque_nm': states[-1]['input_torque'] if states else math.nan,
    }


def passed(summary: dict[str, Any], injected: bool) -> bool:
    """The exit code's rule: balanced (or the fault handled), and the drive left IDLE."""
    ok = summary.get('fault_handled') if injected else summary.get('balanced')
    return bool(ok) and summary.get('drive_final_state') == 'IDLE'


#: The swing-up goal (docs/guides/swing_up.md): caught within this of the first push, s ...
SWING_UP_CATCH_BY_S = 10.0
#: ... the cart never beyond this, m.
SWING_UP_CART_M = 0.30
_SWING_UP, _CATCH, _BALANCE = (MODE_CODE[m] for m in (SWING_UP, CATCH, BALANCE))


def mode_name(code: float) -> str:
    """The name of a status row's mode code ('-' for NaN or a code out of range)."""
    return MODES[int(code)] if code == code and 0 <= code < len(MODES) else '-'


@dataclass(frozen=True)
class ModeTimeline:
    """What the controller's modes did over a run (the status rows' times and mode codes)."""

    #: Time of the first swing-up row (the first push), None if none.
    push: float | None
    #: Time of the first catch or balance row, None if none.
    catch: float | None
    #: Time of the first balance row (the hand-over to the law), None if none.
    handover: float | None
    #: Changes from catch or balance back to swing-up.
    fall_backs: int
    #: Changes into catch.
    catches: int
    #: The last row's mode name ('-' without rows).
    final_mode: str


def mode_timeline(times: Sequence[float], modes: Sequence[float]) -> ModeTimeline:
    """The swing-up's mode figures, read the same way by ``fdtsmc hil`` and ``fdtsmc demo``."""
    codes = list(modes)
    rows = list(zip(times, codes))
    pairs = list(zip(codes, codes[1:]))
    push = next((float(t) for t, m in rows if m == _SWING_UP), None)
    catch = next((float(t) for t, m in rows if m in (_CATCH, _BALANCE)), None)
    handover = next((float(t) for t, m in rows if m == _BALANCE), None)
    return ModeTimeline(
        push=push,
        catch=catch,
        handover=handover,
        fall_backs=int(sum(a in (_CATCH, _BALANCE) and b == _SWING_UP for a, b in pairs)),
        catches=int(sum(a != _CATCH and b == _CATCH for a, b in pairs)),
        final_mode=mode_name(codes[-1]) if codes else '-',
    )


def swing_up(
    rows: Sequence[tuple[float, float, float]],
    events: Sequence[dict],
    diags: Sequence[tuple[float, int, str]],
    t_arm: float,
    upto: float,
    th: Thresholds = DEFAULT,
) -> dict[str, Any]:
    """A run from hanging: the controller's modes (status rows (t, mode, energy)) and the truth.

    Time to upright is the first catch minus the first push; swings count two reversals of
    the true pole's rate between them; fall-backs are changes from catch or balance back to
    swing-up; the balance figures (``balance``) are taken from the hand-over to the law
    (the first ``balance`` row) to ``upto``, so ``balanced`` and ``tight`` judge what the
    catch delivered, not the swinging.
    """
    rows = [r for r in rows if t_arm <= r[0] <= upto]
    s: dict[str, Any] = {}
    timeline = mode_timeline([t for t, _, _ in rows], [m for _, m, _ in rows])
    t_push, t_catch, t_hand = timeline.push, timeline.catch, timeline.handover
    s['first_push_s'] = None if t_push is None else t_push - t_arm
    s['time_to_upright_s'] = (
        None if t_push is None or t_catch is None or t_catch < t_push else t_catch - t_push
    )
    s['handover_s'] = None if t_hand is None else t_hand - t_arm
    s['fall_backs'] = timeline.fall_backs
    s['catches'] = timeline.catches
    s['final_mode'] = timeline.final_mode
    truth = plant_samples(events, t_arm, upto)
    s['peak_cart_m'] = max((abs(x) for _, x, _ in truth), default=math.nan)
    if t_push is not None:
        end = t_catch if t_catch is not None else upto
        poles = [
            ev['pole'] for ev in events if ev.get('event') == 'plant' and t_push <= ev['t'] <= end
        ]
        rates = [b - a for a, b in zip(poles, poles[1:]) if b != a]
        s['swings'] = sum(a * b < 0 for a, b in zip(rates, rates[1:])) / 2.0
    if t_hand is not None:
        after = balance(events, diags, t_hand, upto, th)
        s.update({k: v for k, v in after.items() if k != 'balanced_s'})
        s['balanced_after_handover_s'] = after['balanced_s']
    else:
        s['balanced'] = False
    caught = s['time_to_upright_s'] is not None and s['time_to_upright_s'] <= SWING_UP_CATCH_BY_S
    s['swing_up_goal'] = bool(
        caught
        and s['fall_backs'] == 0
        and s['balanced']
        and s['peak_cart_m'] <= SWING_UP_CART_M
        and s.get('tight')
    )
    return s
