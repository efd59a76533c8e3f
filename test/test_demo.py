"""``fdtsmc demo`` end to end, as a user runs it: three node processes, a bag, a plot.

The default is the rig case (config/rig.yaml's controller on the realistic sim plant); the
paper's printed case is ``--paper``. Each summary names its case and its goal's verdict.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from fdtsmc_ros.control.config import sim_config
from fdtsmc_ros.model.family import realistic_rig, worst_corner
from fdtsmc_ros.model.rig_physics import sim_plant
from fdtsmc_ros.runs.demo_cases import RIG_FORCE_LIMIT, rig_params
from fdtsmc_ros.sim.metrics import RIG_GOAL

pytestmark = pytest.mark.ros


def demo(*args: str, timeout: float = 150) -> tuple[int, str]:
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'demo', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return res.returncode, res.stdout + res.stderr


def read_bag(bag: Path) -> tuple[dict[str, int], list[float], list[float]]:
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        sensed = [
            reader.deserialize(raw, c.msgtype).position[1]
            for c, _, raw in reader.messages()
            if c.topic == '/joint_states'
        ]
        truth = [
            reader.deserialize(raw, c.msgtype).position[1]
            for c, _, raw in reader.messages()
            if c.topic == '/cartpole_sim/ground_truth'
        ]
    return counts, sensed, truth


def check_loop_recorded(counts: dict[str, int]) -> None:
    """Each loop topic the recorder was given is in the bag (a topic dropped whole fails here)."""
    from fdtsmc_ros.model.names import absolute
    from fdtsmc_ros.runs.demo_cases import RECORDED

    for topic in map(absolute, RECORDED):
        assert counts.get(topic, 0) > 0, (topic, counts)


def truth_in_last(bag: Path, seconds: float) -> list[float]:
    """The true pole angles stamped in the last ``seconds`` of the controlled run.

    By stamp, not by count: a recorder starved of CPU (it runs at normal scheduling here)
    holds fewer than 1000 a second, and the last 5000 would then reach back into the start.
    To the controller's last tick (`truth_while_controlled`: the pole leans unopposed after).
    """
    end = status_stamps(bag)[-1]
    with AnyReader([bag]) as reader:
        rows = [
            (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position[1])
            for m in (
                reader.deserialize(raw, c.msgtype)
                for c, _, raw in reader.messages()
                if c.topic == '/cartpole_sim/ground_truth'
            )
        ]
    return [a for t, a in rows if end - seconds <= t <= end]


def truth_while_controlled(bag: Path) -> list[float]:
    """The true pole angles recorded up to the controller's last status (its last tick).

    The controller stops before the sim: after its last tick the pole leans unopposed, which
    is no part of the run being judged (docs/results/demo.md, "20 runs in a row").
    """
    with AnyReader([bag]) as reader:
        rows = [(c.topic, t, c, raw) for c, t, raw in reader.messages()]
        last = max(t for topic, t, _, _ in rows if topic == '/fdtsmc_controller/status')
        return [
            reader.deserialize(raw, c.msgtype).position[1]
            for topic, t, c, raw in rows
            if topic == '/cartpole_sim/ground_truth' and t <= last
        ]


@pytest.mark.parametrize('which, make', [('realistic', realistic_rig), ('worst', worst_corner)])
def test_rig_case_sim_is_the_family_case(which, make) -> None:
    """The sim the demo starts has the case's plant, and its encoders count as the case's."""
    case = make()
    params = rig_params(which)
    sim = params['/**/cartpole_sim']['ros__parameters']  # keyed for any namespace
    # Against the figures as written down, not the function that made the section: the
    # realistic rig as docs/guides/simulation.md and the demo's title give it, the rig's
    # encoders and pulley as config/rig.yaml ships them, a plant that waits for a command.
    if which == 'realistic':
        written = {'m_c': 0.411, 'm_p': 0.078, 'L': 0.175, 'cart_coulomb': 0.5}
        written |= {'cart_viscous': 1.0, 'pole_damping': 0.001, 'actuation_delay': 0.0025}
        written |= {'actuation_lag': 0.0005, 'x0': [0.06, 0.0, 0.0, 0.0]}
        assert {k: sim[k] for k in written} == written
    assert (sim['pole_cpr'], sim['cart_cpr'], sim['pulley_radius']) == (500, 500, 0.0125)
    assert sim['quantize'] is True and sim['hold_until_command'] is True
    assert sim['system'] == 'cartpole' and sim['disturbance_bound'] == 0.0
    cfg = sim_config(sim)
    assert sim_plant(cfg) == case.plant
    assert (cfg.actuation_delay, cfg.actuation_lag, cfg.x0) == (case.delay, case.lag, case.x0)
    assert cfg.force_limit == pytest.approx(24.5, rel=1e-3) == RIG_FORCE_LIMIT
    pole, cart = case.encoders()
    for v in np.linspace(-0.2, 0.2, 2001):
        assert cfg.pole_encoder.count(v) == pole.count(v)
        assert cfg.cart_encoder.count(v) == cart.count(v)
    assert abs(case.x0[0]) <= params['/**/fdtsmc_controller']['ros__parameters']['engage_angle']


def stamps(bag: Path) -> tuple[np.ndarray, float]:
    """The bag's /joint_states header stamps (s, wall clock, recorded order), the release.

    The release: the stamp of the sim's first ground truth that left x0 (where the demo's
    own watch starts the run).
    """
    js: list[float] = []
    truth: list[tuple[float, tuple[float, ...]]] = []
    with AnyReader([bag]) as reader:
        for c, _, raw in reader.messages():
            if c.topic in ('/joint_states', '/cartpole_sim/ground_truth'):
                m = reader.deserialize(raw, c.msgtype)
                t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                if c.topic == '/joint_states':
                    js.append(t)
                else:
                    truth.append((t, (*m.position, *m.velocity)))
    released = next(t for t, x in truth if x != truth[0][1])
    return np.array(js), released


def status_stamps(bag: Path) -> np.ndarray:
    """The controller's status rows' own stamps (its ticks, time.time())."""
    from fdtsmc_ros.model.joints import STATUS_INDEX as F

    with AnyReader([bag]) as reader:
        return np.array(
            [
                reader.deserialize(raw, c.msgtype).data[F['stamp']]
                for c, _, raw in reader.messages()
                if c.topic == '/fdtsmc_controller/status'
            ]
        )


def check_sample_stream(bag: Path, sim_section: dict) -> None:
    """The bag's /joint_states against the run it records, from the bag.

    The run: from the sim's release (`stamps`) to the controller's last tick. The sim
    publishes once per tick on its grid of absolute deadlines: so at most one sample per
    period of the run, each recorded once, in order, those recorded one after the other a
    period apart at the median, the first at the release (the held x0 before it).

    No lower bound on the count: the demo runs this case's recorder at normal scheduling,
    and on this shared host (others' four CPU-bound jobs) it kept 19% to 99% of the
    samples. Attributing each gap to a stall (the suite's probe, one at the loop's
    priority) or to the recorder's own wait for a CPU (/proc schedstat) was tried: a run
    left 2 of 34 gaps unexplained, and a deliberate 40 ms drop passed as starvation.
    """
    sim = sim_config(sim_section)
    period = sim.publish_every / sim.physics_rate_hz
    (js, released), ticks = stamps(bag), status_stamps(bag)
    ran = ticks[-1] - released
    run = js[(js >= released) & (js <= ticks[-1])]
    gaps = np.diff(run)
    print(
        f'demo ran {ran:.2f} s: {run.size} samples of {ran / period:.0f} periods, '
        f'median spacing {np.median(gaps) * 1e3:.3f} ms, max gap {gaps.max() * 1e3:.1f} ms'
    )
    assert js[0] <= released + period, (js[0], released)
    assert np.all(np.diff(js) > 0)  # each sample once, in the order published
    assert run.size <= ran / period + 1
    # the sim's rate: between samples recorded one after the other (a starved recorder
    # loses many, and the spacing of all of them would say its loss, not the rate)
    adjacent = gaps[gaps < 1.5 * period]
    assert adjacent.size and np.median(adjacent) == pytest.approx(period, rel=0.02)


def test_demo_default_is_the_rig_case_and_is_tight(tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    code, out = demo('--duration', '20', '--bag', str(bag), '--out', str(tmp_path))
    assert 'summary, case rig: the shipped rig defaults (config/rig.yaml' in out, out
    assert 'on the realistic rig: m_c 0.411 kg' in out and 'cart Coulomb 0.50 N' in out
    assert 'goal of the rig case met: yes' in out, out
    assert code == 0, out
    assert (tmp_path / 'demo_rig_realistic.yaml').is_file()
    check_sample_stream(bag, rig_params('realistic')['/**/cartpole_sim']['ros__parameters'])
    counts, sensed, truth = read_bag(bag)
    check_loop_recorded(counts)
    # the pole starts where the case puts it (0.06 rad), inside the 0.1 rad engage window
    assert abs(sensed[0] - 0.06) <= 2 * math.pi / 500
    assert max(abs(a) for a in truth_in_last(bag, 5.0)) <= 2 * 2 * math.pi / 500  # 2 counts


def check_plot(path: Path) -> None:
    """demo.png as plot_run draws it: 9 x 9 in at 100 dpi, the true and measured traces.

    Each is a line of its own colour (the default cycle's first two), not a blank axes.
    """
    import matplotlib
    from matplotlib.colors import to_rgb
    import matplotlib.image

    img = matplotlib.image.imread(path)
    assert img.shape[:2] == (900, 900), img.shape
    for colour in matplotlib.rcParams['axes.prop_cycle'].by_key()['color'][:2]:
        near = np.all(np.abs(img[:, :, :3] - np.array(to_rgb(colour))) < 0.05, axis=2)
        assert int(near.sum()) >= 100, (colour, int(near.sum()))


def test_demo_paper_case_balances_and_leaves_bag_and_plot(tmp_path: Path) -> None:
    from fdtsmc_ros.params import files
    from fdtsmc_ros.runs.demo_cases import paper_case

    bag = tmp_path / 'bag'
    code, out = demo('--paper', '--duration', '10', '--bag', str(bag), '--out', str(tmp_path))
    assert 'summary, case paper: the printed FDTSMC12 case' in out, out
    assert 'peak |u|' in out and 'goal of the paper case met: yes' in out, out
    assert code == 0, out
    check_plot(tmp_path / 'demo.png')
    check_sample_stream(bag, files.section(paper_case().params, 'cartpole_sim'))
    counts, sensed, truth = read_bag(bag)
    check_loop_recorded(counts)
    # The sensor stream starts at the paper's x0, one 500 count/rev quantum below it
    # (the sim holds x0 until the recorder listens) ...
    assert -0.5235987755982988 - 2 * math.pi / 500 < sensed[0] <= -0.5235987755982988
    # ... and the pole is up over the last second of the controlled run (by stamp)
    assert max(abs(a) for a in truth_in_last(bag, 1.0)) < 0.1


def test_demo_help_and_bad_arguments() -> None:
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'demo', '--help'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0 and '--duration' in res.stdout and '--paper' in res.stdout
    for args, text in (
        (['--duration', '0'], 'duration must be > 0'),
        (['--params', '/nonexistent.yaml'], 'not found'),
    ):
        res = subprocess.run(
            [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'demo', *args],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert res.returncode == 2 and text in res.stderr, res.stderr
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'demo', '--paper', '--rig', 'worst'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and 'not allowed with' in res.stderr


def test_demo_swing_up_from_hanging_and_its_bag_replays_bit_exact(tmp_path: Path) -> None:
    """``fdtsmc demo --swing-up``: hanging at rest -> swing-up -> catch -> balance, recorded.

    Run once: a host stall longer than the stale timeout (25 ms) zeroes the effort and sends
    the swing-up back to waiting for rest, which the rerun policy (test/conftest.py) covers
    when the stall probe measured it; a catch that runs the cart into the track limit (a
    lost catch, docs/guides/swing_up.md) fails.

    20 s: "tight" is judged over the second half of the balance after the hand-over, and
    catches take up to 10 s (the demo's goal), so at least 5 s are judged, from 5 s after
    the hand-over (a CI run: cart 3.4 cm just after the catch, 0.6 cm 1.3 s later).
    """
    from fdtsmc_ros.bag.replay import load_params, make_config, replay

    bag, run_out = tmp_path / 'bag', tmp_path / 'out'
    code, out = demo(
        '--swing-up',
        '--duration',
        '20',
        '--bag',
        str(bag),
        '--out',
        str(run_out),
        timeout=200,
    )
    log = (run_out / 'controller_node.log').read_text()
    assert 'summary, case swing-up: the shipped rig defaults' in out, out
    assert 'with swing_up: true, from hanging, on the realistic rig' in out, out
    # the progress line (every 0.5 s, live: the 0.5 s of wait_rest may fall between two
    # lines, and a loaded host delays it, so its balance may come after the run's end); the
    # summary below is judged from the bag, the log has every mode change
    assert 'swing-up armed' in out and '[swing_up e ' in out, out
    assert 'summary from the live topics' not in out, out  # judged from the recording
    assert 'fall-backs 0, final mode balance' in out, out
    assert 'caught within 10 s: yes' in out, out
    assert 'goal of the swing-up case met: yes' in out, out
    assert code == 0, out
    upright = float(out.split('time to upright (first push to catch): ')[1].split(' s')[0])
    assert 0.5 < upright < 10.0
    for text in (
        'mode disarmed -> wait_rest',
        'mode wait_rest -> swing_up',
        'mode swing_up -> catch',
        'mode catch -> balance',
    ):
        assert text in log, log
    counts, sensed, truth = read_bag(bag)
    assert abs(abs(sensed[0]) - math.pi) < 0.05  # started hanging
    # up at the end, by the goal's own bound (true pole within RIG_GOAL's counts of 500/rev)
    up = RIG_GOAL['pole_counts'] * 2 * math.pi / 500
    judged = truth_while_controlled(bag)[-2000:]
    assert len(judged) == 2000 and max(abs(math.remainder(a, 2 * math.pi)) for a in judged) <= up
    # Recorded on this machine in this run: bit-exact is the claim here.
    params = run_out / 'demo_swing_up_realistic.yaml'
    result = replay(bag, make_config(load_params(params)))
    assert result.identical, result.report()


def test_demo_swing_up_refuses_the_paper_case() -> None:
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'demo', '--swing-up', '--paper'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and '--swing-up runs the rig case' in res.stderr, res.stderr


def test_demo_runs_counts_the_runs_that_met_the_goal(tmp_path: Path) -> None:
    """``--runs 2``: two demos in a row, each in its own process and folder, and a count.

    Goal met or not on a loaded host, the count must agree with the per-run lines and the
    exit code with the count; each folder holds its own run's summary and logs.
    """
    code, out = demo('--runs', '2', '--duration', '3', '--no-record', '--out', str(tmp_path))
    lines = [ln for ln in out.splitlines() if ln.startswith('run ')]
    assert [ln.split(':')[0] for ln in lines] == ['run 1/2', 'run 2/2'], out
    met = sum(': goal met;' in ln for ln in lines)
    assert f'demo: goal met on {met} of 2 consecutive runs' in out, out
    assert code == (0 if met == 2 else 1), out
    for i in (1, 2):
        folder = tmp_path / f'run_{i:02d}'
        text = (folder / 'demo.txt').read_text()
        assert 'summary, case rig' in text and 'goal of the rig case met:' in text, text
        assert (folder / 'controller_node.log').is_file() and (folder / 'demo.png').is_file()
    assert demo('--runs', '0')[0] == 2


def test_ctrl_c_during_runs_lets_the_running_demo_stop_its_nodes(tmp_path: Path) -> None:
    """Ctrl-C in the second of three runs: that demo stops its nodes and says what ran.

    SIGINT to the process group, as a terminal sends it. The demo stops its nodes in order
    and writes its summary (no traceback: rclpy's own SIGINT handler has shut its context
    down first), and the tally counts the runs before.
    """

    def default_sigint() -> None:  # a shell's background job would inherit SIGINT ignored
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    cmd = [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'demo', '--runs', '3']
    cmd += ['--duration', '8', '--no-record', '--out', str(tmp_path)]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    second = tmp_path / 'run_02' / 'demo.txt'
    end = time.monotonic() + 120
    while time.monotonic() < end and 't   2.' not in (
        second.read_text() if second.exists() else ''
    ):
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert 'run 2/3: interrupted' in out and 'of the 1 runs before' in out, out
    assert 'run 3/3' not in out and not (tmp_path / 'run_03').exists(), out
    text = second.read_text()
    assert 'interrupted: stopping the nodes' in text and 'summary, case rig' in text, text
    assert 'Traceback' not in text, text
