"""``fdtsmc demo``: the cart-pole on ROS 2 as three processes, with live progress and a verdict.

sim_node, controller_node and recorder_node start as separate processes with one params
file. Two cases (``demo_cases``): by default the rig case, the shipped rig defaults
(config/rig.yaml) on the realistic sim plant (``model.family.realistic_rig``: friction,
actuator delay and lag, off-centre encoder zeros, the law's model the nominal Table 1 one),
the pole starting inside the engage window; ``--paper`` the paper's printed case
(config/cartpole_sim.yaml). This process watches the controller's status, its effort and
the sim's ground truth, prints a progress line, then a summary that names the case and
says whether its goal was met (the rig case: tight over the last seconds), and leaves the
bag, the params file that ran and a PNG plot behind.

``--swing-up`` (docs/guides/swing_up.md): the rig case from hanging. The sim starts with the pole
hanging at rest (as the swing-up study starts it), the controller with ``swing_up: true``;
once the controller runs, this process arms it (``/fdtsmc_controller/swing_up_start``). The
progress line shows the mode and the pole's energy, the summary the time to upright (first
catch minus first push), the swings, the peak cart excursion, the fall-backs and the
balance after the hand-over, judged by the swing-up goal.
"""

from __future__ import annotations

import argparse
from datetime import datetime
import math
from pathlib import Path
import sys
import time

import numpy as np

from fdtsmc_ros.control.swing_up_modes import BALANCE, MODE_CODE
from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.model.names import CONTROLLER_NODE, service
from fdtsmc_ros.nodes.realtime import normal_scheduling_here
from fdtsmc_ros.runs.demo_cases import (
    PAPER_POLE_RAD,
    PAPER_WINDOW_S,
    RIG_CASES,
    DemoCase,
    paper_case,
    params_case,
    pole_step,
    rig_case,
)
from fdtsmc_ros.runs.hil_analysis import (
    SWING_UP_CART_M,
    SWING_UP_CATCH_BY_S,
    mode_name,
    mode_timeline,
)
from fdtsmc_ros.runs.procs import raise_priority, start_node
from fdtsmc_ros.sim.metrics import RIG_GOAL, judged_window, settle_time, within_rig_goal

SWING_UP_DURATION_S = 30.0
SERVICE_START = service(CONTROLLER_NODE, 'swing_up_start')
#: The controller asks for real time (SCHED_FIFO, mlockall, nodes.realtime); the summary
#: says whether the host granted it.
REALTIME = ['-p', 'realtime:=true']


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        '--duration',
        type=float,
        default=None,
        help=f'seconds of closed loop (20; {SWING_UP_DURATION_S:g} with --swing-up)',
    )
    p.add_argument(
        '--swing-up',
        action='store_true',
        help='the rig case from the pole hanging at rest: the controller swings it '
        'up, catches it and hands over to the rig law (docs/guides/swing_up.md)',
    )
    which = p.add_mutually_exclusive_group()
    which.add_argument(
        '--paper',
        action='store_true',
        help="the paper's printed case (config/cartpole_sim.yaml: FDTSMC12 on "
        'first differences at 500 Hz, x0 = [-pi/6, 0, 0, 0], disturbances) '
        'instead of the rig case',
    )
    which.add_argument(
        '--rig',
        choices=RIG_CASES,
        default='realistic',
        help='the sim plant of the rig case: realistic (default; '
        "core.family.realistic_rig) or worst (the family's worst corner)",
    )
    which.add_argument('--params', default=None, help='your own params file for all three nodes')
    p.add_argument(
        '--bag', default=None, help='bag directory to record (default out/demo_<time>/bag)'
    )
    p.add_argument(
        '--out',
        default=None,
        help="directory for the plot and logs (default: the bag directory's parent)",
    )
    p.add_argument('--no-record', action='store_true', help='do not start the recorder')
    p.add_argument(
        '--runs',
        type=int,
        default=1,
        help='run the demo this many times in a row, each in its own process and folder '
        '(OUT/run_01, ...), and say on how many the goal was met (exit 0 only if on all)',
    )


def swing_up_case(which: str, out: Path) -> DemoCase:
    """The rig case from hanging, swing_up: true; its params file written into ``out``."""
    import yaml

    from fdtsmc_ros.model import family
    from fdtsmc_ros.params import files
    from fdtsmc_ros.runs.demo_cases import describe_controller, rig_params
    from fdtsmc_ros.studies.swing_up_study import hanging_x0

    params = rig_params(which)
    rig = family.realistic_rig() if which == 'realistic' else family.worst_corner()
    files.block(params, 'cartpole_sim')['x0'] = [float(v) for v in hanging_x0(rig)]
    controller = files.block(params, CONTROLLER_NODE)
    controller['swing_up'] = True
    path = out / f'demo_swing_up_{which}.yaml'
    header = (
        f"# fdtsmc demo --swing-up: config/rig.yaml's controller with swing_up: true on "
        f'the {which} sim plant (core.family), the pole hanging at rest.\n'
    )
    path.write_text(header + yaml.safe_dump(params, sort_keys=False), encoding='utf-8')
    title = (
        f'swing-up: the shipped rig defaults (config/rig.yaml: '
        f'{describe_controller(controller)}) with swing_up: true, from hanging, on the '
        f'{rig.describe()}'
    )
    return DemoCase('swing-up', title, path, 'swing_up', int(controller.get('pole_cpr', 500)))


def choose_case(args: argparse.Namespace, out: Path) -> DemoCase:
    if getattr(args, 'swing_up', False):
        return swing_up_case(args.rig, out)
    if args.params:
        return params_case(Path(args.params))
    if args.paper:
        return paper_case()
    return rig_case(args.rig, out)


def run(args: argparse.Namespace) -> int:
    if args.duration is None:
        args.duration = SWING_UP_DURATION_S if args.swing_up else 20.0
    if args.swing_up and (args.paper or args.params):
        print(
            'error: --swing-up runs the rig case (config/rig.yaml on the --rig plant); not '
            'with --paper or --params',
            file=sys.stderr,
        )
        return 2
    if args.duration <= 0:
        print('error: --duration must be > 0', file=sys.stderr)
        return 2
    if args.params and not Path(args.params).is_file():
        print(f'error: params file {args.params} not found', file=sys.stderr)
        return 2
    if args.runs < 1:
        print('error: --runs must be at least 1', file=sys.stderr)
        return 2
    stamp = datetime.now().strftime('%Y%m%d-%H%M%S')
    bag = Path(args.bag) if args.bag else Path('out') / f'demo_{stamp}' / 'bag'
    out = Path(args.out) if args.out else bag.parent
    if args.runs > 1:
        return repeat(args, out)
    if not args.no_record and bag.exists() and any(bag.iterdir()):
        print(f'error: {bag} exists and is not empty; choose another --bag', file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    case = choose_case(args, out)
    import rclpy  # here, so that `fdtsmc paper` and --help never load ROS

    from fdtsmc_ros.nodes.demo_monitor import Monitor

    # The judge keeps up with the loop on a loaded host: real time below the loop's
    # priority where permitted, its children not (they ask for their own).
    judge = monitor_realtime()
    rclpy.init()
    monitor = Monitor()
    monitor.start()
    children = []
    code = 0
    try:
        base = ['--params-file', str(case.params)]
        if not args.no_record:
            # With swing-up the bag is meant to replay bit for bit, so the recorder must not
            # drop a sample on a busy machine: it runs real-time too.
            children.append(
                start_node(
                    'recorder_node',
                    base + ['-p', f'output:={bag}'],
                    out,
                    preexec=raise_priority if case.goal == 'swing_up' else normal_scheduling_here,
                )
            )
        wait = 1 if args.no_record else 2  # controller (and recorder) on /joint_states
        if case.goal == 'swing_up' and not args.no_record:
            # For a bag that replays bit for bit, the recorder must hold every sample the
            # controller measures and every status row from its first on (the swing-up's
            # unwrap, rates, observer and mode timers all start there). The recorder
            # subscribes to a topic when it sees a publisher of it, so this process shows it
            # /joint_states and the status first (publishers that never publish): its
            # subscriptions then exist before the sim and the controller start, and match
            # them as the controller's own do.
            _announce_topics(monitor)
            _wait_for_log(
                children[0],
                ('recording /joint_states', 'recording /fdtsmc_controller/status'),
                children,
                30.0,
            )
        # The loop's processes real-time where permitted (SCHED_FIFO 10, else nice -10), as
        # on the rig: on a busy machine a starved sim leaves 30 ms gaps in /joint_states,
        # and the controller goes stale (25 ms at the rig defaults) and lets go.
        children.append(
            start_node(
                'sim_node',
                base + ['-p', f'wait_for_subscribers:={wait}'],
                out,
                preexec=raise_priority,
            )
        )
        # The controller last, once the recorder listens (it subscribes when it sees the
        # sim's publisher): the sim then lets go at the first command. A controller started
        # earlier acts on the held pose for as long as the recorder takes, and a law with
        # integral action or an effort-fed observer winds up against the hold.
        if not args.no_record:
            _wait_for_listener(monitor, children, 30.0)
        # Real-time from the start, as fdtsmc hil starts it: its own rt_priority comes after
        # rclpy.init, too late for the DDS threads that deliver its joint states.
        children.append(start_node('controller_node', base + REALTIME, out, preexec=raise_priority))
        print(f'demo: {case.title}', flush=True)
        print(
            f'demo: sim, controller{"" if args.no_record else ", recorder"} started '
            f'({case.params}); logs in {out}',
            flush=True,
        )
        code = _watch(monitor, children, args.duration, case.goal == 'swing_up')
    except KeyboardInterrupt:
        print('\ninterrupted: stopping the nodes', file=sys.stderr)
        code = 130
    finally:
        # Controller first (it leaves a zero command), the recorder last (it records that).
        for child in sorted(
            children, key=lambda c: ['controller_node', 'sim_node', 'recorder_node'].index(c.name)
        ):
            rc = child.stop()
            if rc not in (0, None) and code == 0:
                print(f'error: {child.name} exited with {rc}:\n{child.tail()}', file=sys.stderr)
                code = 1
        monitor.stop()
        monitor.destroy_node()
        if rclpy.ok():  # a Ctrl-C has shut the context down already (rclpy's SIGINT handler)
            rclpy.shutdown()
    if not args.no_record and code == 0:
        # The recorder (real time, every message) is the record of the run: the summary is
        # judged from it, not from what this process took live, which a loaded host can
        # starve (the progress line above is the live view).
        why = monitor.take_bag(bag)
        if why:
            print(f'demo: summary from the live topics: {why}', file=sys.stderr)
    if monitor.status:
        summary = summarise(monitor, case)
        summary['source'] = monitor.source
        print(summary_text(summary, case))
        print(f'realtime: {realtime_verdict(children)}; this monitor: {judge}')
        plot = out / 'demo.png'
        plot_run(monitor, plot, case)
        print(f'plot: {plot}')
        if code == 0 and not summary.get('goal_met'):
            code = 1
    if not args.no_record and (bag / 'metadata.yaml').exists():
        print(f'bag: {bag}  (fdtsmc bag info {bag})')
    return code


#: What ``--runs`` sets for each run itself, rather than passing it on.
PER_RUN = ('runs', 'out', 'bag')


def passed_on(args: argparse.Namespace) -> list[str]:
    """The command line of one run of ``--runs``: every option as given, but PER_RUN."""
    same = ['--duration', repr(args.duration)]
    same += ['--swing-up'] if args.swing_up else []
    same += ['--paper'] if args.paper else ['--params', args.params] if args.params else []
    same += ['--rig', args.rig] if not (args.paper or args.params) else []
    same += ['--no-record'] if args.no_record else []
    return same


def repeat(args: argparse.Namespace, out: Path) -> int:
    """``--runs N``: N demos in a row, each in a fresh process and its own OUT/run_NN.

    A fresh process each: one run's DDS participants or a stuck child cannot carry into the
    next, so a run's verdict is its own.
    """
    import subprocess

    same = passed_on(args)
    met = 0
    for i in range(1, args.runs + 1):
        folder = out / f'run_{i:02d}'
        folder.mkdir(parents=True, exist_ok=True)
        where = ['--out', str(folder)] + ([] if args.no_record else ['--bag', str(folder / 'bag')])
        cmd = [sys.executable, '-m', 'fdtsmc_ros.cli.main', 'demo', *same, *where]
        with open(folder / 'demo.txt', 'w', encoding='utf-8') as log:
            child = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
            try:
                rc = child.wait()
            except KeyboardInterrupt:
                # The Ctrl-C reached the demo too (one process group): let it stop its nodes
                # in order and write its summary, rather than kill it as subprocess.run does.
                child.wait()
                print(f'run {i}/{args.runs}: interrupted; {folder}', file=sys.stderr)
                print(f'demo: interrupted; goal met on {met} of the {i - 1} runs before ({out})')
                return 130
        text = (folder / 'demo.txt').read_text(encoding='utf-8')
        verdict = next(
            (ln.strip() for ln in text.splitlines() if ln.strip().startswith('tight over')), ''
        )
        met += rc == 0
        state = 'goal met' if rc == 0 else f'goal NOT met (exit {rc})'
        print(f'run {i}/{args.runs}: {state}; {verdict or "no summary"}; {folder}', flush=True)
    print(f'demo: goal met on {met} of {args.runs} consecutive runs ({out})')
    return 0 if met == args.runs else 1


MONITOR_PRIORITY = 5  # SCHED_FIFO for the demo's monitor: above normal load, below the loop's 10


def monitor_realtime() -> str:
    """SCHED_FIFO at MONITOR_PRIORITY for this process where permitted; what it got, in words.

    Before rclpy.init, so the DDS threads and the monitor's spin thread inherit it (threads
    take their creator's policy; the kernel's reset-on-fork would reset them too). Every node
    this process starts sets its own scheduling in its preexec (raise_priority, or
    normal_scheduling_here).
    """
    from fdtsmc_ros.nodes import realtime

    return realtime.apply(MONITOR_PRIORITY, lock_memory=False).scheduling


def realtime_verdict(children) -> str:
    """The controller's own line on the real-time request (nodes.realtime), or why none."""
    from fdtsmc_ros.nodes.realtime import GRANTED_TAG, REFUSED_TAG

    for child in children:
        if child.name != 'controller_node':
            continue
        for line in child.log_path.read_text(errors='replace').splitlines():
            for tag in (GRANTED_TAG, REFUSED_TAG):
                if tag in line:
                    return line[line.index(tag) :]
    return 'not reported by the controller'


def _announce_topics(monitor) -> None:
    """Publishers (never used) of the sensor and status topics, for the recorder to see."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from fdtsmc_ros.model.names import JOINT_STATES_TOPIC, STATUS_TOPIC
    from fdtsmc_ros.nodes.common import sensor_qos

    monitor.create_publisher(JointState, JOINT_STATES_TOPIC, sensor_qos())
    monitor.create_publisher(Float64MultiArray, STATUS_TOPIC, sensor_qos())


def _wait_for_log(child, texts: tuple[str, ...], children, timeout: float) -> None:
    """Until every text is in the child's log (or a child dies, or timeout)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and all(c.alive() for c in children):
        child.log.flush()
        log = child.log_path.read_text()
        if all(t in log for t in texts):
            return
        time.sleep(0.05)


def _wait_for_listener(monitor, children, timeout: float) -> None:
    """Until the recorder subscribes to /joint_states (or a child dies, or timeout)."""
    from fdtsmc_ros.model.names import JOINT_STATES_TOPIC

    end = time.monotonic() + timeout
    while time.monotonic() < end and all(c.alive() for c in children):
        if monitor.count_subscribers(JOINT_STATES_TOPIC) >= 1:
            return
        time.sleep(0.05)  # the monitor spins in its own thread


def _start_swing_up(monitor, children, timeout: float = 30.0) -> str | None:
    """Arm the controller's swing-up (asking again if Fast DDS drops the reply); None if not."""
    from std_srvs.srv import Trigger

    client = monitor.create_client(Trigger, SERVICE_START)
    end = time.monotonic() + timeout
    while time.monotonic() < end and all(c.alive() for c in children):
        if not client.wait_for_service(timeout_sec=0.1):
            continue
        future = client.call_async(Trigger.Request())
        resend = time.monotonic() + 4.0
        while not future.done() and time.monotonic() < min(resend, end):
            time.sleep(0.01)  # the monitor's thread completes the future
        if future.done():
            res = future.result()
            return res.message if res.success else None
    return None


def _watch(monitor, children, duration: float, swing_up: bool = False) -> int:

    start = None
    deadline_boot = time.monotonic() + 30.0
    last_print = 0.0
    while True:
        time.sleep(0.05)  # the monitor takes the messages in its own thread
        for child in children:
            if not child.alive():
                print(f'\nerror: {child.name} stopped early:\n{child.tail()}', file=sys.stderr)
                return 1
        now = time.monotonic()
        if start is None:
            # The run starts when the plant does: the sim holds x0 (and says so on its
            # ground truth) until the controller and the recorder listen.
            if monitor.truth and monitor.truth[-1] != monitor.truth[0]:
                start = now
                if swing_up:
                    # Armed only now: a swing-up armed against the held x0 would push a
                    # plant that does not move.
                    said = _start_swing_up(monitor, children)
                    if said is None:
                        print(
                            f'error: {SERVICE_START} did not arm the swing-up; see the logs',
                            file=sys.stderr,
                        )
                        return 1
                    print(f'demo: {said}', flush=True)
            elif now > deadline_boot:
                print(
                    'error: the sim was not released from x0 after 30 s (no joint states, '
                    'or nothing listening); see the logs',
                    file=sys.stderr,
                )
                return 1
            continue
        t = now - start
        if now - last_print >= 0.5 and monitor.status:
            last_print = now
            s = monitor.status[-1]
            x = monitor.truth[-1]
            state = 'engaged' if s[F['engaged']] else 'idle'
            if swing_up:
                state = f'{mode_name(s[F["mode"]])} e {s[F["energy"]]:+.2f}'
                x = (x[0], math.remainder(x[1], 2.0 * math.pi))
            print(
                f'\r t {t:5.1f}/{duration:g} s  pole {x[1]:+.3f} rad  cart {x[0]:+.3f} m  '
                f'u {s[F["u"]]:+7.2f} N  [{state}]   ',
                end='',
                flush=True,
            )
        if t >= duration:
            print()
            return 0


def summarise(monitor, case: DemoCase) -> dict:
    """The run's figures and whether the case's goal was met (``goal_met``)."""
    status = np.array(monitor.status)
    truth = np.array(monitor.truth_t_x)
    if truth.size:  # from the sim's release: the held x0 before it is no part of the run
        moved = np.flatnonzero(np.any(truth[:, 1:] != truth[0, 1:], axis=1))
        truth = truth[max(0, moved[0] - 1) :] if moved.size else truth
    if truth.size and status.size:
        # To the controller's last tick: the controller stops first, and the sim's truth
        # after it (the pole falling under a zero command until the sim stops, 0.03 rad in
        # one run of 20) is no part of the closed loop that the goal judges.
        ended = truth[truth[:, 0] <= status[-1, F['stamp']]]
        truth = ended if len(ended) > 1 else truth
    if truth.size and case.goal == 'swing_up':
        truth = truth.copy()  # the sim's true angle is continuous: upright is 2 pi k
        truth[:, 2] = np.remainder(truth[:, 2] + math.pi, 2.0 * math.pi) - math.pi
    out = {'case': case.name, 'samples': len(status)}
    if truth.size:
        t = truth[:, 0] - truth[0, 0]
        x = np.column_stack([truth[:, 2], np.zeros(len(t)), truth[:, 1], np.zeros(len(t))])
        out['settle_time_s'] = settle_time(t, x)
        out['final_pole_rad'] = float(truth[-1, 2])
        out['final_cart_m'] = float(truth[-1, 1])
        tail = truth[t >= t[-1] - PAPER_WINDOW_S]
        out['last5s_pole_max_rad'] = float(np.max(np.abs(tail[:, 2])))
        out['last5s_cart_max_m'] = float(np.max(np.abs(tail[:, 1])))
        out.update(_tight(monitor, truth, case))
        window = judged_window(float(t[-1]), PAPER_WINDOW_S)
        out['upright_window_s'] = window
        out['upright_pole_max_rad'] = float(np.max(np.abs(truth[t >= t[-1] - window, 2])))
    u = status[:, F['u']]
    out['peak_effort_N'] = float(np.max(np.abs(u)))
    dur = status[-1, F['stamp']] - status[0, F['stamp']]
    out['effort_tv_per_s'] = float(np.sum(np.abs(np.diff(u))) / dur) if dur > 0 else math.nan
    period = status[1:, F['period_s']]
    period = period[period > 0]
    if period.size:
        nominal = float(np.median(period))
        err = np.abs(period - nominal) * 1e6
        out['loop_rate_hz'] = 1.0 / nominal
        # Ticks a second, whatever their spacing (a status lost on the way drops its period
        # from the mean, not from the count): the rate foreign traffic must not move.
        out['ticks_per_s'] = 1.0 / float(np.mean(period))
        out['period_err_p50_us'] = float(np.percentile(err, 50))
        out['period_err_p99_us'] = float(np.percentile(err, 99))
        out['period_err_max_us'] = float(err.max())
    out['compute_p50_us'] = float(np.median(status[:, F['compute_s']]) * 1e6)
    # Tick start to publish (the compute field): a storm or a flood must not lengthen it.
    out['compute_p99_us'] = float(np.percentile(status[:, F['compute_s']], 99) * 1e6)
    if case.goal == 'swing_up':
        out.update(swing_up_figures(status, truth, bool(out.get('tight'))))
        out['goal_met'] = bool(out.get('swing_up_goal'))
    elif case.goal == 'tight':
        out['goal_met'] = bool(out.get('tight'))
    else:
        out['goal_met'] = out.get('upright_pole_max_rad', math.inf) < PAPER_POLE_RAD
    return out


def swing_up_figures(status: np.ndarray, truth: np.ndarray, tight: bool) -> dict:
    """The swing-up's figures from the status rows' modes and the sim's true state.

    Times on the sample clock (the status rows' sample stamps, the truth's stamps): time to
    upright is the first catch minus the first push; swings count two reversals of the true
    pole's rate while the swing-up acts; fall-backs are changes from catch or balance back to
    swing-up; the balance figures (``_tight``) are taken after the hand-over only.
    """
    modes = mode_timeline(status[:, F['sample_stamp']], status[:, F['mode']])
    push, catch, handover = modes.push, modes.catch, modes.handover
    out: dict = {}
    out['first_push_s'] = float(push - truth[0, 0]) if push is not None and truth.size else None
    if push is not None and catch is not None:
        out['time_to_upright_s'] = float(catch - push)
    out['handover_s'] = (
        float(handover - truth[0, 0]) if handover is not None and truth.size else None
    )
    out['fall_backs'] = modes.fall_backs
    out['catches'] = modes.catches
    out['final_mode'] = modes.final_mode
    if truth.size:
        out['peak_cart_m'] = float(np.max(np.abs(truth[:, 1])))
        if push is not None:
            last = catch if catch is not None else truth[-1, 0]
            swing = truth[(truth[:, 0] >= push) & (truth[:, 0] <= last)]
            rate = np.diff(np.unwrap(swing[:, 2]))
            rate = rate[np.abs(rate) > 1e-9]
            out['swings'] = float(np.sum(np.diff(np.sign(rate)) != 0)) / 2.0
    caught = (
        out.get('time_to_upright_s') is not None and out['time_to_upright_s'] <= SWING_UP_CATCH_BY_S
    )
    out['swing_up_goal'] = bool(
        caught
        and out['fall_backs'] == 0
        and out.get('peak_cart_m', math.inf) <= SWING_UP_CART_M
        and out['final_mode'] == BALANCE
        and tight
    )
    return out


def _tight(monitor, truth: np.ndarray, case: DemoCase) -> dict:
    """core.metrics.RIG_GOAL's figures over the last window, at most the run's second half.

    With the swing-up, at most the second half of the time since the hand-over.

    The true pole in counts, the cart, and sum |du| / s of the efforts the controller sent.
    """
    t_end = truth[-1, 0]
    window = judged_window(t_end - truth[0, 0])
    if case.goal == 'swing_up':
        # The second half of the balance after the hand-over, as hil_analysis.balance and
        # rig_verdict judge a short run: the balance the swing-up delivers, not the catch's
        # own transient (a hand-over late in the run was judged on the cart still settling).
        status = np.array(monitor.status)
        mode = status[:, F['mode']]
        balance = np.flatnonzero(mode == MODE_CODE[BALANCE])
        since = t_end - status[balance[0], F['sample_stamp']] if balance.size else 0.0
        window = max(0.0, judged_window(since, window))
    tail = truth[truth[:, 0] >= t_end - window]
    efforts = np.array(monitor.efforts) if monitor.efforts else np.zeros((0, 2))
    recent = efforts[efforts[:, 0] >= efforts[-1, 0] - window, 1] if len(efforts) else efforts
    out = {
        'window_s': float(window),
        'window_pole_max_counts': float(np.max(np.abs(tail[:, 2]))) / pole_step(case),
        'window_cart_max_m': float(np.max(np.abs(tail[:, 1]))),
        'window_effort_tv_per_s': (
            float(np.sum(np.abs(np.diff(recent)))) / window
            if len(recent) > 1 and window > 0
            else math.nan
        ),
    }
    out['tight'] = within_rig_goal(
        out['window_pole_max_counts'], out['window_cart_max_m'], out['window_effort_tv_per_s']
    )
    return out


def summary_text(s: dict, case: DemoCase) -> str:
    def f(key, fmt):
        v = s.get(key)
        return 'n/a' if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)

    def yes(v) -> str:
        return 'yes' if v else 'NO'

    goal = (
        f'  tight over the last {f("window_s", "{:.0f} s")} (pole <= '
        f'{RIG_GOAL["pole_counts"]:g} counts, cart <= {RIG_GOAL["cart_m"] * 100:g} cm, sum '
        f'|du| <= {RIG_GOAL["tv_per_s"]:g} N/s): pole {f("window_pole_max_counts", "{:.1f}")}'
        f' counts, cart {f("window_cart_max_m", "{:.3f} m")}, sum |du| '
        f'{f("window_effort_tv_per_s", "{:.1f} N/s")}: {yes(s.get("tight"))}'
    )
    upright = (
        f'  pole within {PAPER_POLE_RAD:g} rad over the last '
        f'{f("upright_window_s", "{:.0f} s")}: {f("upright_pole_max_rad", "{:.4f} rad")}'
        f': {yes(s.get("upright_pole_max_rad", math.inf) < PAPER_POLE_RAD)}'
    )
    swing = []
    if case.goal == 'swing_up':
        swing = [
            f'  time to upright (first push to catch): {f("time_to_upright_s", "{:.2f} s")}'
            f' (first push at {f("first_push_s", "{:.2f} s")}, hand-over to the law at '
            f'{f("handover_s", "{:.2f} s")}), swings {f("swings", "{:.1f}")}, catches '
            f'{f("catches", "{:d}")}, fall-backs {f("fall_backs", "{:d}")}, final mode '
            f'{s.get("final_mode", "-")}',
            f'  peak |cart|: {f("peak_cart_m", "{:.3f} m")} (goal <= '
            f'{SWING_UP_CART_M:g} m); caught within {SWING_UP_CATCH_BY_S:g} s: '
            f'{yes((s.get("time_to_upright_s") or math.inf) <= SWING_UP_CATCH_BY_S)}',
            '  balance after the hand-over:',
        ]
    lines = [
        f'summary, case {case.title}',
        *swing,
        f'  (status and effort {s.get("source", "as received here")}; timing from the controller)',
        f'  settling time (|x1|, |x3| <= 0.02 to the end): {f("settle_time_s", "{:.2f} s")}',
        f'  last 5 s: |pole| <= {f("last5s_pole_max_rad", "{:.4f} rad")}, '
        f'|cart| <= {f("last5s_cart_max_m", "{:.3f} m")}',
        f'  peak |u|: {f("peak_effort_N", "{:.2f} N")}, '
        f'sum |du|/s: {f("effort_tv_per_s", "{:.1f} N/s")}',
        goal if case.goal in ('tight', 'swing_up') else upright,
        f'  loop: {f("loop_rate_hz", "{:.1f} Hz")} ({f("ticks_per_s", "{:.1f}")} ticks/s), '
        f'period error p50 {f("period_err_p50_us", "{:.0f} us")}, p99 '
        f'{f("period_err_p99_us", "{:.0f} us")}, max {f("period_err_max_us", "{:.0f} us")}; '
        f'tick to publish p50 {f("compute_p50_us", "{:.1f} us")}, p99 '
        f'{f("compute_p99_us", "{:.1f} us")}',
        f'  goal of the {case.name} case met: {yes(s.get("goal_met"))}',
    ]
    return '\n'.join(lines)


def plot_run(monitor, path: Path, case: DemoCase) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    status = np.array(monitor.status)
    truth = np.array(monitor.truth_t_x)
    if truth.size and case.goal == 'swing_up':
        truth[:, 2] = np.remainder(truth[:, 2] + math.pi, 2.0 * math.pi) - math.pi
    t0 = truth[0, 0] if truth.size else status[0, F['stamp']]
    fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    if truth.size:
        ax[0].plot(truth[:, 0] - t0, truth[:, 2], label='true')
        ax[1].plot(truth[:, 0] - t0, truth[:, 1], label='true')
    ts = status[:, F['stamp']] - t0
    ax[0].plot(ts, status[:, F['x1']], lw=0.7, label='measured (counts)')
    ax[1].plot(ts, status[:, F['x3']], lw=0.7, label='measured (counts)')
    ax[2].plot(ts, status[:, F['u']], lw=0.7)
    ax[3].plot(ts, status[:, F['sigma1']], lw=0.7, label='sigma1')
    ax[3].plot(ts, status[:, F['sigma2']], lw=0.7, label='sigma2')
    for a, label in zip(ax, ['pole x1 (rad)', 'cart x3 (m)', 'effort u (N)', 'surfaces']):
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[0].legend()
    ax[3].legend()
    ax[3].set_xlabel('t (s)')
    fig.suptitle(f'fdtsmc demo, {case.name} case: closed loop over ROS 2')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
