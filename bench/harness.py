"""``fdtsmc bench``: speed, timing and throughput on the machine at hand, side by side.

Every figure is measured in this run; the README says how each is taken. The machine is
shared and noisy, so compare ratios within one run rather than figures across runs.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import statistics
import sys
import tempfile
import time
import timeit

import numpy as np

from fdtsmc_ros.core.disturbance import Disturbance
from fdtsmc_ros.core.gains import LAWS
from fdtsmc_ros.core.joints import STATUS_FIELDS
from fdtsmc_ros.core.laws import NUMPY_OPS, make_core, make_law
from fdtsmc_ros.core.plants import CartPole
from fdtsmc_ros.core.presets import CARTPOLE_X0, recommended
from fdtsmc_ros.core.simulate import rig_sensing, simulate
from fdtsmc_ros.procs import start_node
from fdtsmc_ros.resources import config_file

F = {name: i for i, name in enumerate(STATUS_FIELDS)}
STATE = (0.05, -0.2, 0.1, 0.05)
GOALS = {'controller_step_us.FDTSMC12': ('<=', 5.0), 'sim_realtime_factor': ('>=', 100.0),
         'batch_rollout_steps_per_s': ('>=', 1e6), 'recorder.msgs_per_s': ('>=', 5000.0),
         'can.frames_per_s': ('>=', 9000.0), 'latency_us.p99': ('<', 1000.0)}


def controller_step_us(quick: bool) -> tuple[dict[str, float], dict[str, float]]:
    """Median per-call time of law.step (math path) and of the same step on numpy scalars."""
    plant = CartPole()
    number = 2000 if quick else 20000
    out, numpy_out = {}, {}
    for law_name in LAWS:
        law = make_law(plant, law_name, recommended('cartpole', law_name)[1])
        runs = timeit.repeat('step(x, 1e-3)', globals={'step': law.step, 'x': STATE},
                             number=number, repeat=5)
        out[law_name] = statistics.median(runs) / number * 1e6
    law_name = 'FDTSMC12'
    core = make_core(NUMPY_OPS, plant, law_name, recommended('cartpole', law_name)[1])
    xs = [np.float64(v) for v in STATE]
    z0 = np.float64(0.0)
    runs = timeit.repeat(lambda: core(*xs, z0, 1e-3), number=number // 4, repeat=5)
    numpy_out[law_name] = statistics.median(runs) / (number // 4) * 1e6
    return out, numpy_out


def sim_realtime_factor(quick: bool, control_rate: float = 1000.0) -> float:
    """One rollout: FDTSMC12, 1 kHz RK4 physics, 500 count/rev encoders, disturbances."""
    plant = CartPole()
    law = make_law(plant, 'FDTSMC12', recommended('cartpole', 'FDTSMC12')[1])
    duration = 3.0 if quick else 20.0
    t0 = time.perf_counter()
    simulate(plant, law, CARTPOLE_X0, duration, control_rate=control_rate,
             sensing=rig_sensing(), disturbance=Disturbance(0.0873, 1))
    return duration / (time.perf_counter() - t0)


def batch_rollout_steps_per_s(quick: bool) -> tuple[float, dict]:
    """Vectorised Monte Carlo: N rollouts with random x0 and disturbance seeds, ideal sensing."""
    from fdtsmc_ros.paper.batch import rollout
    n, duration = (200, 2.0) if quick else (1000, 10.0)
    rng = np.random.default_rng(0)
    x0 = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n),
                          rng.uniform(-0.5, 0.5, n), rng.uniform(-0.2, 0.2, n)])
    gains = [recommended('cartpole', 'FDTSMC12')[1]] * n
    dist = [Disturbance(0.0873, seed) for seed in range(n)]
    t0 = time.perf_counter()
    res = rollout(CartPole(), 'FDTSMC12', gains, x0, duration, disturbance=dist)
    wall = time.perf_counter() - t0
    steps = n * (round(duration * 1000) + 1)
    settled = float(np.mean(np.isfinite(res.settle_time_s)))
    return steps / wall, {'rollouts': n, 'duration_s': duration, 'settled_fraction': settled}


# ----------------------------------------------------------------------------- ROS 2 parts

def _percentiles(values_us: np.ndarray) -> dict[str, float]:
    return {'p50': float(np.percentile(values_us, 50)), 'p99': float(np.percentile(values_us, 99)),
            'max': float(values_us.max()), 'n': int(values_us.size)}


def controller_run(rate: float, timer: str, seconds: float, work: Path, rt: int = 0,
                   extra: tuple[str, ...] = ()) -> dict:
    """The controller node against the sim at ``rate``, its loop driven by ``timer``.

    Both loops run the same tick (law, effort and status publishing) under the same load, so
    their period errors compare like for like.
    """
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from fdtsmc_ros.nodes.common import sensor_qos
    params = ['--params-file', str(config_file('cartpole_sim')), '-p', f'rate_hz:={rate}',
              '-p', f'timer:={timer}', '-p', f'rt_priority:={rt}',
              *(a for e in extra for a in ('-p', e))]
    status: list[list[float]] = []
    node = rclpy.create_node(f'bench_probe_{int(rate)}_{timer}')
    node.create_subscription(Float64MultiArray, '/fdtsmc_controller/status',
                             lambda m: status.append(list(m.data)), sensor_qos(1000))
    sim = start_node('sim_node', params, work, name=f'sim_{rate:g}_{timer}')
    ctl = start_node('controller_node', params, work, name=f'ctl_{rate:g}_{timer}')
    try:
        end = time.monotonic() + 20.0
        while len(status) < 100 and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        status.clear()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        ctl.stop()
        sim.stop()
        node.destroy_node()
    s = np.array(status)
    period = s[:, F['period_s']]
    err = np.abs(period[period > 0] - 1.0 / rate) * 1e6
    # Sensor-to-command: the sim's sample stamp to the controller's publish time, for each
    # sample at the first tick that used it (both are this machine's system clock).
    first_use = np.r_[True, np.diff(s[:, F['sample_stamp']]) != 0]
    rows = s[first_use & np.isfinite(s[:, F['sample_stamp']])]
    lat = (rows[:, F['stamp']] - rows[:, F['sample_stamp']]) * 1e6
    return {'period_err_us': _percentiles(err), 'latency_us': _percentiles(lat),
            'sample_age_at_tick_us': _percentiles(rows[:, F['sample_age_s']] * 1e6),
            'compute_us_p50': float(np.median(s[:, F['compute_s']]) * 1e6)}


def dds_floor(seconds: float, work: Path) -> dict:
    """Publish (stamped, one process) to callback (this process), plain rclpy, 1 kHz."""
    import rclpy
    from sensor_msgs.msg import JointState

    from fdtsmc_ros.nodes.common import sensor_qos
    from fdtsmc_ros.procs import start
    lat: list[float] = []
    node = rclpy.create_node('bench_dds_floor')
    node.create_subscription(
        JointState, '/bench/stamped',
        lambda m: lat.append(time.time() - m.header.stamp.sec - m.header.stamp.nanosec * 1e-9),
        sensor_qos(1))
    pub = start('stamped_publisher', [sys.executable, '-m', 'bench.stamped_publisher',
                                      str(seconds + 2.0)], work,
                cwd=Path(__file__).resolve().parent.parent)
    try:
        while pub.alive():
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        pub.stop()
        node.destroy_node()
    values = np.array(lat[500:]) * 1e6
    return _percentiles(values) if values.size else {'p50': math.nan, 'p99': math.nan}


def loop_and_latency(rate: float, seconds: float, work: Path, rt: int = 0) -> dict:
    """The deadline loop, then the same node on an rclpy timer, at ``rate``."""
    ours = controller_run(rate, 'deadline', seconds, work, rt)
    timer = controller_run(rate, 'rclpy', seconds, work, rt)
    return {'rate_hz': rate, 'rt_priority': rt, 'period_err_us': ours['period_err_us'],
            'rclpy_timer_period_err_us': timer['period_err_us'],
            'latency_us': ours['latency_us'], 'rclpy_timer_latency_us': timer['latency_us'],
            'sample_age_at_tick_us': ours['sample_age_at_tick_us'],
            'compute_us_p50': ours['compute_us_p50']}


def recorder_ramp(quick: bool, work: Path) -> dict:
    """The recorder at rising rates; the figure is the highest rate recorded without a loss."""
    runs = [recorder(rate, 1.0 if quick else 3.0, work / f'rec_{int(rate)}')
            for rate in ((2000.0,) if quick else (6000.0, 12000.0, 20000.0))]
    lossless = [r for r in runs if r['dropped'] == 0]
    best = max(lossless, key=lambda r: r['msgs_per_s']) if lossless else runs[0]
    return {'msgs_per_s': best['msgs_per_s'], 'dropped': best['dropped'], 'sent': best['sent'],
            'recorded': best['recorded'], 'by_rate': runs}


def recorder(rate: float, seconds: float, work: Path) -> dict:
    """Publish JointState reliably at a fixed rate into the recorder; count what the bag holds."""
    import rclpy
    from sensor_msgs.msg import JointState

    from fdtsmc_ros.bag import BagReader
    from fdtsmc_ros.nodes.common import reliable_qos
    work.mkdir(parents=True, exist_ok=True)
    bag = work / 'bag'
    rec = start_node('recorder_node', ['-p', f'output:={bag}', '-p',
                                       'topics:=[/bench/joint_states]'], work)
    node = rclpy.create_node('bench_blaster')
    pub = node.create_publisher(JointState, '/bench/joint_states', reliable_qos(1000))
    try:
        end = time.monotonic() + 20
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(0.5)
        msg = JointState()
        msg.name = ['slider_to_cart', 'cart_to_pole']
        n = int(rate * seconds)
        burst = max(1, int(rate / 1000))   # paced per millisecond by sleeping, not spinning,
        t0 = time.perf_counter()           # so the publisher leaves the recorder its core
        for k in range(n):
            msg.header.stamp.sec, msg.header.stamp.nanosec = k // 1000, (k % 1000) * 1000000
            msg.position = [k * 1e-6, 0.0]
            msg.effort = [0.0, 0.0]
            pub.publish(msg)
            if (k + 1) % burst == 0:
                left = t0 + (k + 1) / rate - time.perf_counter()
                if left > 0:
                    time.sleep(left)
        sent_for = time.perf_counter() - t0
        time.sleep(1.5)
    finally:
        rec.stop()
        node.destroy_node()
    with BagReader(bag) as reader:
        got = reader.topics['/bench/joint_states'].message_count
    return {'msgs_per_s': n / sent_for, 'sent': n, 'recorded': got, 'dropped': n - got}


def can(quick: bool) -> dict:
    """Encode, send, receive, decode through python-can; round trip across processes."""
    import can as pycan

    from fdtsmc_ros.can import protocol as p
    from fdtsmc_ros.can.pty_hub import bench as hub_bench
    n = 20000 if quick else 100000
    tx = pycan.Bus(interface='virtual', channel='fdtsmc-bench', receive_own_messages=False)
    rx = pycan.Bus(interface='virtual', channel='fdtsmc-bench')
    t0 = time.perf_counter()
    decoded = 0
    for k in range(n):
        tx.send(p.set_input_torque(0, 0.001 * (k % 100)))
        msg = rx.recv(0.0)
        if msg is not None:
            p.decode(msg, cmds=None)
            decoded += 1
    while (msg := rx.recv(0.0)) is not None:
        p.decode(msg)
        decoded += 1
    wall = time.perf_counter() - t0
    tx.shutdown()
    rx.shutdown()
    hub = hub_bench(pings=300 if quick else 1000, burst=2000 if quick else 20000,
                    interface='slcan-fast')
    return {'frames_per_s': decoded / wall, 'frames': decoded,
            'rtt_p50_ms': hub['rtt_median_ms'], 'rtt_p99_ms': hub['rtt_p99_ms'],
            'cross_process_rx_frames_per_s': hub['rx_frames_per_s'],
            'rig_bus_load_500hz_1mbit': p.bridge_bus_load(500.0, 1_000_000),
            'bus_load_1khz_1mbit': p.bridge_bus_load(1000.0, 1_000_000)}


def run_all(quick: bool = False, ros: bool = True, rt: int = 0) -> dict:
    out: dict = {}
    print('controller step ...', file=sys.stderr, flush=True)
    out['controller_step_us'], out['controller_step_numpy_scalar_us'] = controller_step_us(quick)
    out['controller_step_numpy_ratio'] = (out['controller_step_numpy_scalar_us']['FDTSMC12']
                                          / out['controller_step_us']['FDTSMC12'])
    print('simulation ...', file=sys.stderr, flush=True)
    out['sim_realtime_factor'] = sim_realtime_factor(quick)
    out['sim_realtime_factor_control_200hz'] = sim_realtime_factor(quick, 200.0)
    out['batch_rollout_steps_per_s'], out['batch_rollout'] = batch_rollout_steps_per_s(quick)
    print('CAN ...', file=sys.stderr, flush=True)
    out['can'] = can(quick)
    if ros:
        import rclpy
        work = Path(tempfile.mkdtemp(prefix='fdtsmc-bench-'))
        rclpy.init()
        try:
            seconds = 2.0 if quick else 6.0
            loops = []
            for rate in (1000.0, 500.0):
                print(f'loop at {rate:g} Hz ...', file=sys.stderr, flush=True)
                loops.append(loop_and_latency(rate, seconds, work, rt))
            first = loops[0]
            node, timer = first['period_err_us'], first['rclpy_timer_period_err_us']
            out['loop'] = {'rate_hz': first['rate_hz'],
                           'period_err_p50_us': node['p50'], 'period_err_p99_us': node['p99'],
                           'period_err_max_us': node['max'],
                           'rclpy_timer_period_err_p50_us': timer['p50'],
                           'rclpy_timer_period_err_p99_us': timer['p99'],
                           'rclpy_timer_period_err_max_us': timer['max'], 'by_rate': loops}
            out['latency_us'] = {'p50': first['latency_us']['p50'],
                                 'p99': first['latency_us']['p99'],
                                 'rclpy_timer_p50': first['rclpy_timer_latency_us']['p50'],
                                 'rclpy_timer_p99': first['rclpy_timer_latency_us']['p99'],
                                 'sample_age_at_tick_p50': first['sample_age_at_tick_us']['p50']}
            out['latency_us']['dds_floor'] = dds_floor(seconds, work)
            print('recorder ...', file=sys.stderr, flush=True)
            out['recorder'] = recorder_ramp(quick, work)
        finally:
            rclpy.shutdown()
    out['machine'] = {'cpus': os.cpu_count(), 'python': sys.version.split()[0],
                      'load_avg_1min': os.getloadavg()[0], 'quick': quick}
    return out


def _get(d: dict, dotted: str):
    for key in dotted.split('.'):
        d = d[key]
    return d


def table(r: dict) -> str:
    rows = [('figure', 'value', 'goal', 'met')]
    def add(name: str, value: float, fmt: str = '{:.3g}') -> None:
        goal = GOALS.get(name)
        met = ''
        if goal is not None:
            op, target = goal
            met = 'yes' if (value <= target if op == '<=' else value >= target if op == '>='
                            else value < target) else 'NO'
        rows.append((name, fmt.format(value), f'{goal[0]} {goal[1]:g}' if goal else '', met))
    for law, v in r['controller_step_us'].items():
        add(f'controller_step_us.{law}', v, '{:.2f}')
    add('controller_step_numpy_scalar_us.FDTSMC12',
        r['controller_step_numpy_scalar_us']['FDTSMC12'], '{:.2f}')
    add('controller_step_numpy_ratio', r['controller_step_numpy_ratio'], '{:.1f}')
    add('sim_realtime_factor', r['sim_realtime_factor'], '{:.1f}')
    add('sim_realtime_factor_control_200hz', r['sim_realtime_factor_control_200hz'], '{:.1f}')
    add('batch_rollout_steps_per_s', r['batch_rollout_steps_per_s'], '{:.3g}')
    if 'loop' in r:
        lp = r['loop']
        for by in lp['by_rate']:
            hz = f"{by['rate_hz']:g}Hz"
            add(f'loop.{hz}.period_err_p99_us', by['period_err_us']['p99'], '{:.0f}')
            add(f'loop.{hz}.rclpy_timer_period_err_p99_us', by['rclpy_timer_period_err_us']['p99'],
                '{:.0f}')
        add('loop.p99_ratio_node_over_timer',
            lp['period_err_p99_us'] / lp['rclpy_timer_period_err_p99_us'], '{:.2f}')
        rows[-1] = rows[-1][:2] + ('<= 0.5', 'yes' if float(rows[-1][1]) <= 0.5 else 'NO')
        add('latency_us.p50', r['latency_us']['p50'], '{:.0f}')
        add('latency_us.p99', r['latency_us']['p99'], '{:.0f}')
        add('latency_us.rclpy_timer_p99', r['latency_us']['rclpy_timer_p99'], '{:.0f}')
        add('latency_us.dds_floor_p50', r['latency_us']['dds_floor']['p50'], '{:.0f}')
        add('latency_us.dds_floor_p99', r['latency_us']['dds_floor']['p99'], '{:.0f}')
        add('recorder.msgs_per_s', r['recorder']['msgs_per_s'], '{:.0f}')
        add('recorder.dropped', r['recorder']['dropped'], '{:.0f}')
    add('can.frames_per_s', r['can']['frames_per_s'], '{:.0f}')
    add('can.rtt_p99_ms (pty hub, 2 processes)', r['can']['rtt_p99_ms'], '{:.2f}')
    add('can.rig_bus_load_500hz_1mbit', r['can']['rig_bus_load_500hz_1mbit'], '{:.1%}')
    width = [max(len(row[i]) for row in rows) for i in range(4)]
    return '\n'.join('  '.join(c.ljust(w) for c, w in zip(row, width)) for row in rows)


def main(quick: bool = False, json_path: str | None = None, ros: bool = True,
         rt: int = 0) -> int:
    r = run_all(quick, ros, rt)
    print(table(r))
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(r, indent=2, default=float))
        print(f'wrote {json_path}')
    return 0 if all(math.isfinite(v) for v in r['controller_step_us'].values()) else 1
