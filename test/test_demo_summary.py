"""``fdtsmc demo``'s judgement of a swing-up run, on hand-made rows (no processes)."""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np
import pytest

from fdtsmc_ros.cli.demo import _tight
from fdtsmc_ros.control.swing_up_modes import BALANCE, CATCH, MODE_CODE
from fdtsmc_ros.model.joints import STATUS_FIELDS
from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.runs.demo_cases import DemoCase
from fdtsmc_ros.sim.metrics import RIG_GOAL

pytestmark = pytest.mark.pure

DT = 0.005


@dataclass
class Recorded:
    """What demo's monitor holds after a run: status rows, truth (t, cart, pole), efforts."""

    status: list = field(default_factory=list)
    truth_t_x: list = field(default_factory=list)
    efforts: list = field(default_factory=list)


def run(handover_s: float, end_s: float, settle_s: float, cart_settling_m: float) -> Recorded:
    """Balance from ``handover_s``: the cart at ``cart_settling_m`` for ``settle_s``, then 5 mm."""
    rec = Recorded()
    for t in np.arange(0.0, end_s, DT):
        row = [0.0] * len(STATUS_FIELDS)
        row[F['stamp']] = row[F['sample_stamp']] = t
        row[F['mode']] = MODE_CODE[BALANCE if t >= handover_s else CATCH]
        rec.status.append(row)
        cart = cart_settling_m if handover_s <= t < handover_s + settle_s else 0.005
        rec.truth_t_x.append((t, cart, 0.001 * np.cos(t)))  # moving: the sim has let go
        rec.efforts.append((t, 0.0))
    return rec


CASE = DemoCase('rig', 'swing-up', Path('rig.yaml'), 'swing_up')


def figures(rec: Recorded) -> dict:
    return _tight(rec, np.array(rec.truth_t_x), CASE)


def test_a_late_hand_over_is_judged_on_the_second_half_of_its_balance() -> None:
    # hand-over at 14 s of 20: the cart settles from 3.5 cm for 1.3 s (as in a CI run);
    # the last 6 s would include it, the second half of the 6 s since does not
    s = figures(run(14.0, 20.0, 1.3, 0.035))
    assert s['window_s'] == pytest.approx(3.0, abs=DT)
    assert s['window_cart_max_m'] == pytest.approx(0.005)
    assert s['tight']


def test_a_balance_that_stays_off_is_not_tight() -> None:
    # the cart 3.5 cm for 4 s of a 6 s balance: inside the judged second half
    s = figures(run(14.0, 20.0, 4.0, 0.035))
    assert s['window_cart_max_m'] == pytest.approx(0.035)
    assert not s['tight']


def test_an_early_hand_over_is_judged_on_the_goals_window() -> None:
    s = figures(run(5.0, 80.0, 1.3, 0.035))
    assert s['window_s'] == pytest.approx(RIG_GOAL['window_s'])
    assert s['tight']


def test_the_truth_after_the_controllers_last_tick_is_not_judged() -> None:
    """The controller stops first; the pole the sim then lets fall is no part of the run."""
    from fdtsmc_ros.cli.demo import summarise

    rec = run(5.0, 40.0, 0.0, 0.005)
    rig = DemoCase('rig', 'rig', Path('rig.yaml'), 'tight')
    assert summarise(rec, rig)['tight']
    last = rec.truth_t_x[-1][0]
    for k in range(1, 60):  # 0.3 s more of truth, no status: the pole falls to 0.03 rad
        rec.truth_t_x.append((last + k * DT, 0.005, 0.0005 * k))
    s = summarise(rec, rig)
    assert s['tight'] and s['window_pole_max_counts'] < 1.0, s


def test_runs_passes_every_other_option_on_to_each_run() -> None:
    """An option added to the demo but not to ``passed_on`` would be dropped from --runs."""
    import argparse

    from fdtsmc_ros.cli import demo

    ap = argparse.ArgumentParser()
    demo.add_arguments(ap)
    given = {
        '--duration': ['7.25'],
        '--swing-up': [],
        '--rig': ['worst'],
        '--no-record': [],
        '--paper': [],
        '--params': ['x.yaml'],
    }
    options = {
        a.option_strings[0]
        for a in ap._actions
        if a.option_strings and a.dest not in (*demo.PER_RUN, 'help')
    }
    assert options == set(given), options  # a new option: give it here and pass it on
    for flag, value in given.items():
        argv = [flag, *value]
        if flag == '--swing-up':
            argv = [flag, '--duration', '3']
        args = ap.parse_args(argv)
        if args.duration is None:
            args.duration = 20.0
        line = demo.passed_on(args)
        assert flag in line, (flag, line)
        assert all(v in line for v in value), (flag, line)


def test_demo_and_hil_read_the_swing_up_modes_alike() -> None:
    """Wait 0.5 s, swing 2 s, catch 1 s, balance, a fall-back at 6 s: one reading of the modes."""
    from fdtsmc_ros.cli.demo import swing_up_figures
    from fdtsmc_ros.runs import hil_analysis

    status, truth, rows, events = [], [], [], []
    for k in range(2001):  # 10 s at 200 Hz
        t = k * DT
        mode = 1 if t < 0.5 else 2 if t < 2.5 else 3 if t < 3.5 else 4
        mode = 2 if 6.0 <= t < 6.5 else 3 if 6.5 <= t < 7.0 else mode
        pole = math.pi * math.cos(2 * math.pi * (t - 0.5)) if 0.5 <= t < 2.5 else 0.0
        row = [0.0] * len(STATUS_FIELDS)
        row[F['stamp']] = row[F['sample_stamp']] = t
        row[F['mode']] = mode
        status.append(row)
        truth.append((t, 0.01, math.remainder(pole, 2 * math.pi)))
        rows.append((100.0 + t, float(mode), 0.0))
        plant = {'t': 100.0 + t, 'pole': pole, 'cart': 0.01, 'state': 'CLOSED_LOOP_CONTROL'}
        events.append({'event': 'plant', **plant})
    d = swing_up_figures(np.array(status), np.array(truth), tight=True)
    h = hil_analysis.swing_up(rows, events, [], 100.0, 110.0)
    assert d['first_push_s'] == h['first_push_s'] == pytest.approx(0.5)
    assert d['time_to_upright_s'] == h['time_to_upright_s'] == pytest.approx(2.0)
    assert d['handover_s'] == h['handover_s'] == pytest.approx(3.5)
    assert d['fall_backs'] == h['fall_backs'] == 1
    assert d['catches'] == h['catches'] == 2
    assert d['final_mode'] == h['final_mode'] == 'balance'
    assert not d['swing_up_goal'] and not h['swing_up_goal']  # the fall-back
