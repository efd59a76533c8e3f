"""``fdtsmc bench``: speed, timing and throughput on the machine at hand, side by side.

Every figure is measured in this run; docs/results/benchmarks.md says how each is taken. The
machine is shared and noisy, so compare ratios within one run rather than figures across runs.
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

from fdtsmc_ros.bench.host_stalls import is_ready, read_stalls, worst_overrun
from fdtsmc_ros.control.gains import LAWS
from fdtsmc_ros.control.laws import NUMPY_OPS, make_core, make_law
from fdtsmc_ros.control.presets import CARTPOLE_X0, recommended
from fdtsmc_ros.control.timing import percentile_summary
from fdtsmc_ros.model.disturbance import Disturbance
from fdtsmc_ros.model.joints import STATUS_FIELDS
from fdtsmc_ros.model.joints import STATUS_INDEX as F
from fdtsmc_ros.model.plants import CartPole
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.runs.procs import raise_priority, start_node
from fdtsmc_ros.sim.simulate import rig_sensing, simulate

STATE = (0.05, -0.2, 0.1, 0.05)
GOALS = {
    'controller_step_us.FDTSMC12': ('<=', 5.0),
    'sim_realtime_factor': ('>=', 100.0),
    'batch_rollout_steps_per_s': ('>=', 1e6),
    'recorder.msgs_per_s': ('>=', 5000.0),
    'can.frames_per_s': ('>=', 9000.0),
    'controller_cpu_fraction': ('<=', 0.25),
    'rig_latency_us.p99': ('<', 1500.0),
    'bag_writer.bag_writer_msgs_per_s': ('>=', 20000.0),
}
# The composed chain against the CAN round trip of the same run (machines differ by 2x).
COMPOSED_GOALS = {'p50': ('<=', 1.5), 'p99': ('<=', 2.0)}
# The probe beside each rig rehearsal: a stall of 1 ms is already a third of the chain's
# largest maxima measured here, so it is counted; 0.5 ms sleeps resolve it.
STALL_PROBE_PERIOD_S = 0.0005
# The rig rehearsals' figures: two processes, composed as launched, composed unpinned.
RIG_KEYS = ('rig_latency_us', 'rig_latency_composed_us', 'rig_latency_composed_unpinned_us')
STALL_PROBE_THRESHOLD_S = 0.001


def controller_step_us(quick: bool) -> tuple[dict[str, float], dict[str, float]]:
    """Median per-call time of law.step (math path) and of the same step on numpy scalars."""
    plant = CartPole()
    number = 2000 if quick else 20000
    out, numpy_out = {}, {}
    for law_name in LAWS:
        law = make_law(plant, law_name, recommended('cartpole', law_name)[1])
        runs = timeit.repeat(
            'step(x, 1e-3)', globals={'step': law.step, 'x': STATE}, number=number, repeat=5
        )
        out[law_name] = statistics.median(runs) / number * 1e6
    law_name = 'FDTSMC12'
    core = make_core(NUMPY_OPS, plant, law_name, recommended('cartpole', law_name)[1])
    xs = [np.float64(v) for v in STATE]
    z0 = np.float64(0.0)
    runs = timeit.repeat(lambda: core(*xs, z0, 1e-3), number=number // 4, repeat=5)
    numpy_out[law_name] = statistics.median(runs) / (number // 4) * 1e6
    return out, numpy_out


def catch_predict_us(quick: bool) -> dict[str, float]:
    """Per-call cost of the swing-up's catch prediction (docs/guides/swing_up.md) at 200 Hz.

    config/rig.yaml with ``swing_up: true``, random passes in the catch window: the prediction
    runs on the ticks near upright, inside the control period.
    """
    from fdtsmc_ros.bag.replay import load_params, make_config
    from fdtsmc_ros.control.control_core import ControlCore

    section = load_params(config_file('rig'))
    core = ControlCore(make_config({**section, 'swing_up': True}))
    rng = np.random.default_rng(1)
    states = rng.uniform(
        [-0.3, -3.0, -0.2, -1.0], [0.3, 3.0, 0.2, 1.0], size=(200 if quick else 2000, 4)
    )
    keeps, times = core.predictor.keeps, []
    for x in states:
        x = tuple(float(v) for v in x)
        t0 = time.perf_counter()
        keeps(x)
        times.append(time.perf_counter() - t0)
    return {**percentile_summary(np.asarray(times) * 1e6), 'steps': core.predictor.steps}


def sim_realtime_factor(quick: bool, control_rate: float = 1000.0) -> float:
    """One rollout: FDTSMC12, 1 kHz RK4 physics, 500 count/rev encoders, disturbances."""
    plant = CartPole()
    law = make_law(plant, 'FDTSMC12', recommended('cartpole', 'FDTSMC12')[1])
    duration = 3.0 if quick else 20.0
    t0 = time.perf_counter()
    simulate(
        plant,
        law,
        CARTPOLE_X0,
        duration,
        control_rate=control_rate,
        sensing=rig_sensing(),
        disturbance=Disturbance(0.0873, 1),
    )
    return duration / (time.perf_counter() - t0)


def batch_rollout_steps_per_s(quick: bool) -> tuple[float, dict]:
    """Vectorised Monte Carlo: N rollouts with random x0 and disturbance seeds, ideal sensing."""
    from fdtsmc_ros.studies.batch import rollout

    n, duration = (200, 2.0) if quick else (1000, 10.0)
    rng = np.random.default_rng(0)
    x0 = np.column_stack(
        [
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-0.2, 0.2, n),
        ]
    )
    gains = [recommended('cartpole', 'FDTSMC12')[1]] * n
    dist = [Disturbance(0.0873, seed) for seed in range(n)]
    t0 = time.perf_counter()
    res = rollout(CartPole(), 'FDTSMC12', gains, x0, duration, disturbance=dist)
    wall = time.perf_counter() - t0
    steps = n * (round(duration * 1000) + 1)
    settled = float(np.mean(np.isfinite(res.settle_time_s)))
    return steps / wall, {'rollouts': n, 'duration_s': duration, 'settled_fraction': settled}


# ----------------------------------------------------------------------------- ROS 2 parts

MODES = ('sample', 'deadline', 'rclpy')  # what clocks the controller (parameter ``timer``)


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc), s."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def controller_run(
    rate: float,
    timer: str,
    seconds: float,
    work: Path,
    rt: int = 0,
    sensor_rate: float = 1000.0,
    env: dict[str, str] | None = None,
) -> dict:
    """The controller node against the sim (``sensor_rate`` joint states), clocked by ``timer``.

    Every mode runs the same tick (law, effort and status publishing) under the same load,
    so period errors, latencies and CPU compare like for like.
    """
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from fdtsmc_ros.nodes.common import sensor_qos

    base = ['--params-file', str(config_file('cartpole_sim'))]
    sim_args = [
        *base,
        '-p',
        f'physics_rate_hz:={max(1000.0, sensor_rate)}',
        '-p',
        f'publish_rate_hz:={sensor_rate}',
    ]
    ctl_args = [
        *base,
        '-p',
        f'rate_hz:={rate}',
        '-p',
        f'timer:={timer}',
        '-p',
        f'rt_priority:={rt}',
    ]
    status: list[list[float]] = []
    node = rclpy.create_node(f'bench_probe_{int(rate)}_{timer}')
    node.create_subscription(
        Float64MultiArray,
        '/fdtsmc_controller/status',
        lambda m: status.append(list(m.data)),
        sensor_qos(1000),
    )
    sim = start_node('sim_node', sim_args, work, name=f'sim_{rate:g}_{timer}')
    ctl = start_node(
        'controller_node',
        ctl_args,
        work,
        name=f'ctl_{rate:g}_{timer}',
        env=None if env is None else {**os.environ, **env},
    )
    try:
        end = time.monotonic() + 20.0
        while len(status) < 100 and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        status.clear()
        cpu0, wall0 = _cpu_seconds(ctl.proc.pid), time.monotonic()
        end = wall0 + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        cpu = (_cpu_seconds(ctl.proc.pid) - cpu0) / (time.monotonic() - wall0)
    finally:
        ctl.stop()
        sim.stop()
        node.destroy_node()
    s = np.array(status).reshape(-1, len(STATUS_FIELDS))
    period = s[:, F['period_s']]
    err = np.abs(period[period > 0] - 1.0 / rate) * 1e6
    # Sensor-to-command: the sim's sample stamp to the controller's publish time, for each
    # sample at the first tick that used it (both are this machine's system clock).
    first_use = np.r_[True, np.diff(s[:, F['sample_stamp']]) != 0] if len(s) else np.array([])
    rows = s[first_use.astype(bool) & np.isfinite(s[:, F['sample_stamp']])] if len(s) else s
    lat = (rows[:, F['stamp']] - rows[:, F['sample_stamp']]) * 1e6
    # What of the latency is the way there: stamp to arrival at the controller (latency
    # less the tick's compute and the wait from arrival to the tick), sample mode's floor.
    transit = lat - (rows[:, F['compute_s']] + rows[:, F['sample_age_s']]) * 1e6
    # The sim's own send jitter: its sample stamps against its 1/sensor_rate grid (a sample
    # the controller skipped counts as a gap of whole periods), the clock sample mode follows.
    gaps = np.diff(rows[:, F['sample_stamp']]) * sensor_rate
    stamp_err = np.abs(gaps - np.round(gaps))[gaps > 0.5] / sensor_rate * 1e6
    return {
        'err': err,
        'lat': lat,
        'age': rows[:, F['sample_age_s']] * 1e6,
        'sim_stamp_err': stamp_err,
        'compute': s[:, F['compute_s']] * 1e6,
        'transit': transit,
        'ticks': len(s),
        'seconds': seconds,
        'cpu': cpu,
    }


def _pooled(timer: str, rate: float, rt: int, parts: list[dict]) -> dict:
    """Figures of one mode over its interleaved slices (see loop_and_latency)."""
    cat = {
        k: np.concatenate([p[k] for p in parts])
        for k in ('err', 'lat', 'age', 'compute', 'transit', 'sim_stamp_err')
    }
    wall = sum(p['seconds'] for p in parts)
    return {
        'timer': timer,
        'rate_hz': rate,
        'sensor_rate_hz': 1000.0,
        'rt_priority': rt,
        'period_err_us': percentile_summary(cat['err']),
        'latency_us': percentile_summary(cat['lat']),
        'sample_age_at_tick_us': percentile_summary(cat['age']),
        'sim_to_controller_transit_us': percentile_summary(
            cat['transit'][np.isfinite(cat['transit'])]
        ),
        'sim_stamp_period_err_us': percentile_summary(cat['sim_stamp_err']),
        'compute_us_p50': float(np.median(cat['compute'])) if cat['compute'].size else math.nan,
        'ticks_per_s': sum(p['ticks'] for p in parts) / wall,
        'cpu_fraction': sum(p['cpu'] * p['seconds'] for p in parts) / wall,
        'slices': len(parts),
    }


def dds_floor(seconds: float, work: Path) -> dict:
    return percentile_summary(dds_floor_samples(seconds, work))


def dds_floor_samples(seconds: float, work: Path) -> np.ndarray:
    """Publish (stamped, one process) to a wait on the subscription (this process), 1 kHz.

    The subscriber waits on its one subscription through rclpy's wait set and takes the
    message, as the sample-clocked controller does: what is left is DDS and rclpy's take.
    """
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from sensor_msgs.msg import JointState

    from fdtsmc_ros.nodes.common import NeverSpun, sensor_qos
    from fdtsmc_ros.runs.procs import start

    lat: list[float] = []
    node = rclpy.create_node('bench_dds_floor')
    sub = node.create_subscription(
        JointState, '/bench/stamped', lambda m: None, sensor_qos(1), callback_group=NeverSpun()
    )
    pub = start(
        'stamped_publisher',
        [sys.executable, '-m', 'fdtsmc_ros.bench.stamped_publisher', str(seconds + 2.0)],
        work,
    )
    ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
    try:
        with node.context.handle, sub.handle:
            while pub.alive():
                ws.clear_entities()
                ws.add_subscription(sub.handle)
                ws.wait(50_000_000)
                if ws.is_ready('subscription', 0):
                    while (taken := sub.handle.take_message(JointState, False)) is not None:
                        st = taken[0].header.stamp
                        lat.append(time.time() - st.sec - st.nanosec * 1e-9)
    finally:
        pub.stop()
        node.destroy_node()
    return np.array(lat[500:]) * 1e6


def tick_costs(quick: bool) -> dict:
    """CPU per call (time.thread_time) of the tick's message handling, rclpy against tick_cdr.

    A Float64MultiArray publish with a subscriber in this process, as a message and as
    bytes from a template; a JointState turned into Python objects, and read from its CDR;
    the sim's JointState publish (stamp, two positions, two efforts), as a message and as
    bytes (``JointStateWriter``).
    """
    import rclpy
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from fdtsmc_ros.nodes.common import sensor_qos
    from fdtsmc_ros.nodes.tick_cdr import Float64ArrayWriter, JointStateView, JointStateWriter

    n = 2000 if quick else 10000
    node = rclpy.create_node('bench_tick_costs')
    pub = node.create_publisher(Float64MultiArray, '/bench/tick_costs', sensor_qos())
    node.create_subscription(Float64MultiArray, '/bench/tick_costs', lambda m: None, sensor_qos())
    msg = Float64MultiArray()
    k = len(STATUS_FIELDS)
    msg.layout.dim = [MultiArrayDimension(label=','.join(STATUS_FIELDS), size=k, stride=k)]
    write = Float64ArrayWriter(msg, k)
    js = JointState(name=['slider_to_cart', 'cart_to_pole'], position=[0.1, 0.2])
    raw = serialize_message(js)
    values = [0.5] * k
    js_pub = node.create_publisher(JointState, '/bench/tick_costs_js', sensor_qos())
    node.create_subscription(JointState, '/bench/tick_costs_js', lambda m: None, sensor_qos())
    write_js = JointStateWriter(list(js.name), 2, 0, 2)

    def per_call(fn) -> float:
        t0 = time.thread_time()
        for _ in range(n):
            fn()
        return (time.thread_time() - t0) / n * 1e6

    def publish_message() -> None:
        msg.data = values
        pub.publish(msg)

    def publish_joint_state_message() -> None:
        js.header.stamp = node.get_clock().now().to_msg()
        js.position = [0.1, 0.2]
        js.effort = [0.0, 0.5]
        js_pub.publish(js)

    def publish_joint_state_cdr() -> None:
        sec, nanosec = divmod(node.get_clock().now().nanoseconds, 1_000_000_000)
        js_pub.publish(write_js(sec, nanosec, [0.1, 0.2], [0.0, 0.5]))

    try:
        time.sleep(0.5)
        return {
            'publish_message_us': per_call(publish_message),
            'publish_cdr_bytes_us': per_call(lambda: pub.publish(write(*values))),
            'deserialize_to_python_us': per_call(lambda: deserialize_message(raw, JointState)),
            'read_cdr_view_us': per_call(lambda: JointStateView(raw).positions),
            'sim_publish_message_us': per_call(publish_joint_state_message),
            'sim_publish_cdr_bytes_us': per_call(publish_joint_state_cdr),
            'calls': n,
        }
    finally:
        node.destroy_node()


def effort_publish(quick: bool, work: Path) -> dict:
    """Wall time of the tick's effort publish (bytes, RELIABLE) with sim_node reading it.

    The controller's latency ends when this publish returns; the DDS floor's receiving side
    has no such publish. With a reader in another process Fast DDS does the send in the
    caller's thread, so this is the part of the gap to the floor that no tick code removes.
    """
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from fdtsmc_ros.model.names import EFFORT_TOPIC
    from fdtsmc_ros.nodes.common import reliable_qos
    from fdtsmc_ros.nodes.tick_cdr import Float64ArrayWriter

    node = rclpy.create_node('bench_effort_publish')
    pub = node.create_publisher(Float64MultiArray, EFFORT_TOPIC, reliable_qos())
    write = Float64ArrayWriter(Float64MultiArray(), 1)
    sim = start_node(
        'sim_node',
        ['--params-file', str(config_file('cartpole_sim'))],
        work,
        name='sim_effort_publish',
    )
    try:
        end = time.monotonic() + 20.0
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.05)
        if pub.get_subscription_count() == 0:
            return {**percentile_summary(np.array([])), 'why_null': 'sim_node never subscribed'}
        time.sleep(1.0)
        took = []
        for _ in range(1000 if quick else 5000):
            raw = write(0.0)
            t0 = time.perf_counter()
            pub.publish(raw)
            took.append(time.perf_counter() - t0)
            time.sleep(0.001)
        return percentile_summary(np.array(took) * 1e6)
    finally:
        sim.stop()
        node.destroy_node()


def rig_latency(quick: bool, work: Path, composed: bool = False, scheduling: str = 'fifo') -> dict:
    """``fdtsmc hil --can-log`` (``--composed``: one rig_node), then reply to torque frame.

    ``scheduling`` is hil's: ``fifo`` (SCHED_FIFO only) or ``pinned`` (also memory locked
    and on one CPU, as the rig launch runs the loop by default). Needs
    fdtsmc_ros.bench.rig_latency (from_candump); null with the reason otherwise. A
    rehearsal that exits non-zero raises (the section's error, and the bench's exit 1):
    a figure from a run that failed part-way is not the loop's.
    """
    try:
        from fdtsmc_ros.bench.rig_latency import from_candump
    except ImportError as exc:
        return {
            'p50': None,
            'p99': None,
            'max': None,
            'n': 0,
            'why_null': f'fdtsmc_ros.bench.rig_latency not importable: {exc}',
        }
    import subprocess

    log = work / f'hil{"_composed" if composed else ""}_{scheduling}.candump'
    summary = log.with_suffix('.json')
    cmd = [
        sys.executable,
        '-m',
        'fdtsmc_ros.cli.main',
        'hil',
        '--duration',
        '3' if quick else '10',
        '--can-log',
        str(log),
        '--json',
        str(summary),
        '--scheduling',
        scheduling,
    ] + (['--composed'] if composed else [])
    probe_out = log.with_suffix('.stalls')
    probe_out.unlink(missing_ok=True)
    probe = subprocess.Popen(  # at the loop's priority (hil's fifo), beside the whole run
        [
            sys.executable,
            '-m',
            'fdtsmc_ros.bench.host_stalls',
            str(probe_out),
            '--threshold',
            str(STALL_PROBE_THRESHOLD_S),
            '--period',
            str(STALL_PROBE_PERIOD_S),
        ],
        stdin=subprocess.DEVNULL,
        preexec_fn=raise_priority,
    )
    try:
        probe_deadline = time.monotonic() + 30.0  # a loaded host starts a Python slowly
        while not is_ready(probe_out) and probe.poll() is None:
            if time.monotonic() > probe_deadline:
                break
            time.sleep(0.01)
        probe_ready = is_ready(probe_out)
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        probe_alive = probe.poll() is None  # measured all along, not died part-way
    finally:
        probe.terminate()
        try:
            probe.wait(5)
        except subprocess.TimeoutExpired:
            probe.kill()
            probe.wait()
    wall_minus_mono = time.time() - time.monotonic()  # the probe's clock -> the log's
    said = (res.stderr or res.stdout).strip().splitlines()
    if res.returncode != 0:
        seen = from_candump(log)['n'] if log.is_file() and log.stat().st_size else 0
        raise RuntimeError(
            f'{" ".join(cmd[3:5])}{" --composed" if composed else ""} --scheduling '
            f'{scheduling} exited {res.returncode}'
            f' after {seen} armed torque frames: ' + (said[-1] if said else 'no output')
        )
    if not log.is_file() or log.stat().st_size == 0:
        return {
            'p50': None,
            'p99': None,
            'max': None,
            'n': 0,
            'why_null': f'fdtsmc hil wrote no CAN log (exit {res.returncode}): '
            + (said[-1] if said else 'no output'),
        }
    d = from_candump(log)
    said_json = json.loads(summary.read_text()) if summary.is_file() else {}
    age = said_json.get('sample_age_us', {})
    probe_ok = probe_ready and probe_alive
    probe_why = (
        ''
        if probe_ok
        else 'stall probe never started'
        if not probe_ready
        else 'stall probe died during the run'
    )
    stalls = [  # those inside the armed window the latencies come from
        st
        for st in read_stalls(probe_out)
        if d['armed_from'] is not None
        and st.overlaps(d['armed_from'] - wall_minus_mono, d['armed_to'] - wall_minus_mono)
    ]
    return {
        'p50': d['p50_us'],
        'p99': d['p99_us'],
        'max': d['max_us'],
        'n': d['n'],
        'hil_exit': res.returncode,
        'scheduling': scheduling,  # as asked; as granted (each loop process's policy):
        'loop_scheduling': said_json.get('loop_scheduling'),
        'duration_s': 3.0 if quick else 10.0,
        # how old the sample each tick acted on was (the controller's diagnostics)
        'sample_age_p50': age.get('p50'),
        'sample_age_p99': age.get('p99'),
        # the host beside it while armed: the longest a probe at the loop's priority was
        # kept from running beyond its own sleep (0: never over the threshold), how often;
        # null with the reason when the probe did not measure the whole run
        'worst_stall_us': worst_overrun(stalls, STALL_PROBE_PERIOD_S) * 1e6 if probe_ok else None,
        'stalls_over_threshold': len(stalls) if probe_ok else None,
        **({} if probe_ok else {'stall_probe_why_null': probe_why}),
    }


def loop_and_latency(rate: float, seconds: float, work: Path, rt: int = 0, rounds: int = 2) -> dict:
    """Every mode at ``rate`` against a 1 kHz sensor, interleaved in ``rounds`` slices.

    The machine's load drifts; slicing each mode into rounds (sample, deadline, rclpy,
    [executor between ticks], [DDS floor], then again) puts every figure under the same
    drift, so their ratios compare. At 1 kHz the DDS floor is measured in the same rounds.
    """
    parts: dict[str, list[dict]] = {m: [] for m in MODES}
    between: list[dict] = []
    floor: list[np.ndarray] = []
    for k in range(rounds):
        for timer in MODES:
            print(f'  {timer} ({k + 1}/{rounds}) ...', file=sys.stderr, flush=True)
            parts[timer].append(controller_run(rate, timer, seconds / rounds, work, rt))
        if rate == 1000.0 and not rt:
            # The alternative to the executor thread: one executor pass after each tick.
            between.append(
                controller_run(
                    rate,
                    'sample',
                    seconds / rounds,
                    work,
                    rt,
                    env={'FDTSMC_SAMPLE_EXECUTOR': 'between'},
                )
            )
            floor.append(dds_floor_samples(seconds / rounds, work))
    out = {
        'rate_hz': rate,
        'rt_priority': rt,
        'by_mode': {m: _pooled(m, rate, rt, p) for m, p in parts.items()},
    }
    if between:
        out['sample_executor_between_ticks'] = _pooled('sample', rate, rt, between)
    if floor:
        out['dds_floor_us'] = percentile_summary(np.concatenate(floor))
    return out


def recorder_ramp(quick: bool, work: Path) -> dict:
    """The recorder at rising rates; the figure is the highest rate recorded without a loss.

    ``--quick`` offers one rate above the 5000 msg/s goal (it offered 2000 before, so its
    verdict against the goal was always "no" and said nothing).
    """
    runs = [
        recorder(rate, 1.0 if quick else 3.0, work / f'rec_{int(rate)}')
        for rate in ((6000.0,) if quick else (6000.0, 12000.0, 20000.0))
    ]
    lossless = [r for r in runs if r['dropped'] == 0]
    best = max(lossless, key=lambda r: r['msgs_per_s']) if lossless else runs[0]
    return {
        'msgs_per_s': best['msgs_per_s'],
        'dropped': best['dropped'],
        'sent': best['sent'],
        'recorded': best['recorded'],
        'by_rate': runs,
    }


def recorder(rate: float, seconds: float, work: Path) -> dict:
    """Publish JointState reliably at a fixed rate into the recorder; count what the bag holds."""
    import rclpy
    from sensor_msgs.msg import JointState

    from fdtsmc_ros.bag import BagReader
    from fdtsmc_ros.nodes.common import reliable_qos

    work.mkdir(parents=True, exist_ok=True)
    bag = work / 'bag'
    rec = start_node(
        'recorder_node', ['-p', f'output:={bag}', '-p', 'topics:=[/bench/joint_states]'], work
    )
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
        burst = max(1, int(rate / 1000))  # paced per millisecond by sleeping, not spinning,
        t0 = time.perf_counter()  # so the publisher leaves the recorder its core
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
    from fdtsmc_ros.emulator.pty_hub import bench as hub_bench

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
    hub = hub_bench(
        pings=300 if quick else 1000, burst=2000 if quick else 20000, interface='slcan-fast'
    )
    return {
        'frames_per_s': decoded / wall,
        'frames': decoded,
        'rtt_p50_ms': hub['rtt_median_ms'],
        'rtt_p99_ms': hub['rtt_p99_ms'],
        'rtt_p50_us': hub['rtt_median_ms'] * 1e3,
        'rtt_p99_us': hub['rtt_p99_ms'] * 1e3,
        'cross_process_rx_frames_per_s': hub['rx_frames_per_s'],
        'rig_bus_load_500hz_1mbit': p.bridge_bus_load(500.0, 1_000_000),
        'bus_load_1khz_1mbit': p.bridge_bus_load(1000.0, 1_000_000),
    }


def _section(name: str, fn, *args):
    """One figure group; a failure is recorded (``error``) and the others still run."""
    print(f'{name} ...', file=sys.stderr, flush=True)
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001 - a bench reports what it could not measure
        return {'error': f'{type(exc).__name__}: {exc}'}


def bag_writer(quick: bool) -> dict:
    """fdtsmc_ros.bag.throughput.measure (the mcap library path), where it is installed."""
    try:
        from fdtsmc_ros.bag.throughput import measure
    except ImportError as exc:
        return {'error': f'fdtsmc_ros.bag.throughput not importable: {exc}'}
    return measure(quick)


def ros_figures(quick: bool, rt: int) -> dict:
    """Loop, latency (all modes and the DDS floor in one run), CPU, recorder, rig, bag."""
    import rclpy

    out: dict = {}
    work = Path(tempfile.mkdtemp(prefix='fdtsmc-bench-'))
    rclpy.init()
    try:
        seconds, rounds = (4.0, 2) if quick else (12.0, 4)
        loops = [
            _section(f'loop at {rate:g} Hz', loop_and_latency, rate, seconds, work, 0, rounds)
            for rate in (1000.0, 500.0)
        ]
        if rt:
            loops.append(
                _section(
                    f'loop at 1000 Hz, SCHED_FIFO {rt}',
                    loop_and_latency,
                    1000.0,
                    seconds,
                    work,
                    rt,
                    rounds,
                )
            )
        if 'by_mode' not in loops[0]:
            raise RuntimeError(f'loop figures not measured: {loops[0].get("error")}')
        out['latency_us'] = {
            'dds_floor': loops[0].get('dds_floor_us', {'p50': math.nan, 'p99': math.nan})
        }
        first = loops[0]['by_mode']
        ours, timer = first['sample'], first['rclpy']
        out['loop'] = {
            'rate_hz': 1000.0,
            'mode': 'sample',
            'sensor_period_us': 1000.0,
            'period_err_p50_us': ours['period_err_us']['p50'],
            'period_err_p99_us': ours['period_err_us']['p99'],
            'period_err_max_us': ours['period_err_us']['max'],
            'deadline_period_err_p99_us': first['deadline']['period_err_us']['p99'],
            'rclpy_timer_period_err_p50_us': timer['period_err_us']['p50'],
            'rclpy_timer_period_err_p99_us': timer['period_err_us']['p99'],
            'rclpy_timer_period_err_max_us': timer['period_err_us']['max'],
            'by_rate': loops,
        }
        out['latency_us'].update(
            {
                'p50': ours['latency_us']['p50'],
                'p99': ours['latency_us']['p99'],
                'max': ours['latency_us']['max'],
                'deadline_p50': first['deadline']['latency_us']['p50'],
                'deadline_p99': first['deadline']['latency_us']['p99'],
                'rclpy_timer_p50': timer['latency_us']['p50'],
                'rclpy_timer_p99': timer['latency_us']['p99'],
            }
        )
        out['controller_cpu_fraction'] = ours['cpu_fraction']
        out['controller_cpu_fraction_by_mode'] = {m: r['cpu_fraction'] for m, r in first.items()}
        out['recorder'] = _section('recorder', recorder_ramp, quick, work)
        out['tick_costs'] = _section('tick costs', tick_costs, quick)
        out['effort_publish_us'] = _section(
            'effort publish to another process', effort_publish, quick, work
        )
    finally:
        rclpy.shutdown()
    out['rig_latency_us'] = _section('rig latency (fdtsmc hil)', rig_latency, quick, work)
    # Composed as the rig launch runs it (realtime: SCHED_FIFO, memory locked, the loop on
    # CPU 1), then with SCHED_FIFO alone: what the lock and the pinning buy, same run.
    out['rig_latency_composed_us'] = _section(
        'rig latency, composed (fdtsmc hil --composed --scheduling pinned)',
        rig_latency,
        quick,
        work,
        True,
        'pinned',
    )
    out['rig_latency_composed_unpinned_us'] = _section(
        'rig latency, composed, SCHED_FIFO alone (fdtsmc hil --composed)',
        rig_latency,
        quick,
        work,
        True,
        'fifo',
    )
    return out


def run_all(quick: bool = False, ros: bool = True, rt: int = 0) -> dict:
    out: dict = {}
    print('controller step ...', file=sys.stderr, flush=True)
    out['controller_step_us'], out['controller_step_numpy_scalar_us'] = controller_step_us(quick)
    out['controller_step_numpy_ratio'] = (
        out['controller_step_numpy_scalar_us']['FDTSMC12'] / out['controller_step_us']['FDTSMC12']
    )
    out['catch_predict_us'] = catch_predict_us(quick)
    print('simulation ...', file=sys.stderr, flush=True)
    out['sim_realtime_factor'] = sim_realtime_factor(quick)
    out['sim_realtime_factor_control_200hz'] = sim_realtime_factor(quick, 200.0)
    out['batch_rollout_steps_per_s'], out['batch_rollout'] = batch_rollout_steps_per_s(quick)
    out['can'] = _section('CAN', can, quick)
    out['bag_writer'] = _section('bag writer', bag_writer, quick)
    if ros:
        out.update(ros_figures(quick, rt))
    out['machine'] = {
        'cpus': os.cpu_count(),
        'python': sys.version.split()[0],
        'load_avg_1min': os.getloadavg()[0],
        'quick': quick,
    }
    return out


def _get(d: dict, dotted: str):
    """``d['a']['b']`` for 'a.b'; None where a part is missing or not a number."""
    for key in dotted.split('.'):
        if not isinstance(d, dict) or key not in d:
            return None
        d = d[key]
    return d if isinstance(d, (int, float)) else None


def _ratio(r: dict, num: str, den: str) -> float | None:
    a, b = _get(r, num), _get(r, den)
    return a / b if a is not None and b else None


def table(r: dict) -> str:
    """The figures, each goal and whether it is met, as printed by ``fdtsmc bench``."""
    rows = [('figure', 'value', 'goal', 'met')]

    def add(name: str, value: float | None, fmt: str = '{:.3g}', goal: tuple | None = None) -> None:
        goal = goal or GOALS.get(name)
        met = ''
        if value is None or (isinstance(value, float) and math.isnan(value)):
            rows.append((name, 'n/a', f'{goal[0]} {goal[1]:g}' if goal else '', ''))
            return
        if goal is not None:
            op, target = goal
            met = (
                'yes'
                if (
                    value <= target
                    if op == '<='
                    else value >= target
                    if op == '>='
                    else value < target
                )
                else 'NO'
            )
        rows.append((name, fmt.format(value), f'{goal[0]} {goal[1]:g}' if goal else '', met))

    for law, v in r['controller_step_us'].items():
        add(f'controller_step_us.{law}', v, '{:.2f}')
    add(
        'controller_step_numpy_scalar_us.FDTSMC12',
        r['controller_step_numpy_scalar_us']['FDTSMC12'],
        '{:.2f}',
    )
    add('controller_step_numpy_ratio', r['controller_step_numpy_ratio'], '{:.1f}')
    for key in ('p50', 'p99', 'max'):
        add(f'catch_predict_us.{key}', _get(r, f'catch_predict_us.{key}'), '{:.0f}')
    add('sim_realtime_factor', r['sim_realtime_factor'], '{:.1f}')
    add('sim_realtime_factor_control_200hz', r['sim_realtime_factor_control_200hz'], '{:.1f}')
    add('batch_rollout_steps_per_s', r['batch_rollout_steps_per_s'], '{:.3g}')
    if 'loop' in r:
        for by in r['loop']['by_rate']:
            modes = dict(by.get('by_mode', {}))
            if 'sample_executor_between_ticks' in by:
                modes['sample(executor between ticks)'] = by['sample_executor_between_ticks']
            for mode, run in modes.items():
                hz = f'{by["rate_hz"]:g}Hz{".fifo" if by.get("rt_priority") else ""}'
                add(f'loop.{hz}.{mode}.period_err_p99_us', _get(run, 'period_err_us.p99'), '{:.0f}')
                add(f'loop.{hz}.{mode}.latency_p50_us', _get(run, 'latency_us.p50'), '{:.0f}')
                add(f'loop.{hz}.{mode}.latency_p99_us', _get(run, 'latency_us.p99'), '{:.0f}')
                add(f'loop.{hz}.{mode}.cpu_fraction', _get(run, 'cpu_fraction'), '{:.2f}')
                if mode == 'sample':
                    add(
                        f'loop.{hz}.sample.sim_to_controller_transit_p50_us',
                        _get(run, 'sim_to_controller_transit_us.p50'),
                        '{:.0f}',
                    )
                    add(
                        f'loop.{hz}.sample.sim_to_controller_transit_p99_us',
                        _get(run, 'sim_to_controller_transit_us.p99'),
                        '{:.0f}',
                    )
                    add(
                        f'loop.{hz}.sample.sim_stamp_period_err_p99_us',
                        _get(run, 'sim_stamp_period_err_us.p99'),
                        '{:.0f}',
                    )
        add('loop.period_err_p99_us (sample, 1 kHz)', _get(r, 'loop.period_err_p99_us'), '{:.0f}')
        add(
            'loop.rclpy_timer_period_err_p99_us',
            _get(r, 'loop.rclpy_timer_period_err_p99_us'),
            '{:.0f}',
        )
        add(
            'ratio period_err_p99 sample / rclpy timer',
            _ratio(r, 'loop.period_err_p99_us', 'loop.rclpy_timer_period_err_p99_us'),
            '{:.2f}',
            ('<=', 0.5),
        )
        add('latency_us.p50', _get(r, 'latency_us.p50'), '{:.0f}')
        add('latency_us.p99', _get(r, 'latency_us.p99'), '{:.0f}')
        add('latency_us.dds_floor.p50', _get(r, 'latency_us.dds_floor.p50'), '{:.0f}')
        add('latency_us.dds_floor.p99', _get(r, 'latency_us.dds_floor.p99'), '{:.0f}')
        add(
            'ratio latency p50 / floor p50',
            _ratio(r, 'latency_us.p50', 'latency_us.dds_floor.p50'),
            '{:.2f}',
            ('<=', 1.5),
        )
        add(
            'ratio latency p99 / floor p99',
            _ratio(r, 'latency_us.p99', 'latency_us.dds_floor.p99'),
            '{:.2f}',
            ('<=', 1.3),
        )
        add('controller_cpu_fraction', _get(r, 'controller_cpu_fraction'), '{:.2f}')
        add('recorder.msgs_per_s', _get(r, 'recorder.msgs_per_s'), '{:.0f}')
        add('recorder.dropped', _get(r, 'recorder.dropped'), '{:.0f}')
    for key in (
        'publish_message_us',
        'publish_cdr_bytes_us',
        'deserialize_to_python_us',
        'read_cdr_view_us',
        'sim_publish_message_us',
        'sim_publish_cdr_bytes_us',
    ):
        add(f'tick_costs.{key}', _get(r, f'tick_costs.{key}'), '{:.1f}')
    add(
        'effort_publish_us.p50 (reader in another process)',
        _get(r, 'effort_publish_us.p50'),
        '{:.1f}',
    )
    add('effort_publish_us.p99', _get(r, 'effort_publish_us.p99'), '{:.1f}')
    if 'rig_latency_us' in r:
        add('rig_latency_us.p50', _get(r, 'rig_latency_us.p50'), '{:.0f}')
        add('rig_latency_us.p99', _get(r, 'rig_latency_us.p99'), '{:.0f}')
        add('rig_latency_us.max', _get(r, 'rig_latency_us.max'), '{:.0f}')
    if 'rig_latency_composed_us' in r:
        add('rig_latency_composed_us.p50', _get(r, 'rig_latency_composed_us.p50'), '{:.0f}')
        add('rig_latency_composed_us.p99', _get(r, 'rig_latency_composed_us.p99'), '{:.0f}')
        add('rig_latency_composed_us.max', _get(r, 'rig_latency_composed_us.max'), '{:.0f}')
        for q in ('p50', 'p99', 'max'):
            key = f'rig_latency_composed_unpinned_us.{q}'
            add(key, _get(r, key), '{:.0f}')
        for k in RIG_KEYS:
            add(f'{k}.sample_age_p99', _get(r, f'{k}.sample_age_p99'), '{:.0f}')
            # the max beside the worst host stall a probe saw in the same run
            add(f'{k}.worst_stall_us', _get(r, f'{k}.worst_stall_us'), '{:.0f}')
        for q in ('p50', 'p99'):  # against the floor measured in the same run (issue 24)
            add(
                f'rig_latency_composed_us.{q} / can.rtt_{q}',
                _ratio(r, f'rig_latency_composed_us.{q}', f'can.rtt_{q}_us'),
                '{:.2f}',
                COMPOSED_GOALS[q],
            )
        for q in ('p50', 'p99'):  # reported beside, not a goal: the loop as not launched
            add(
                f'rig_latency_composed_unpinned_us.{q} / can.rtt_{q}',
                _ratio(r, f'rig_latency_composed_unpinned_us.{q}', f'can.rtt_{q}_us'),
                '{:.2f}',
            )
    add('bag_writer.mcap_writer_msgs_per_s', _get(r, 'bag_writer.mcap_writer_msgs_per_s'), '{:.0f}')
    add('bag_writer.bag_writer_msgs_per_s', _get(r, 'bag_writer.bag_writer_msgs_per_s'), '{:.0f}')
    add('can.frames_per_s', _get(r, 'can.frames_per_s'), '{:.0f}')
    add('can.rtt_p99_ms (pty hub, 2 processes)', _get(r, 'can.rtt_p99_ms'), '{:.2f}')
    add('can.rig_bus_load_500hz_1mbit', _get(r, 'can.rig_bus_load_500hz_1mbit'), '{:.1%}')
    errors = [(k, v['error']) for k, v in r.items() if isinstance(v, dict) and 'error' in v]
    width = [max(len(row[i]) for row in rows) for i in range(4)]
    text = '\n'.join('  '.join(c.ljust(w) for c, w in zip(row, width)) for row in rows)
    return text + ''.join(f'\nnot measured: {k}: {e}' for k, e in errors)


def _nulls(v):
    """NaN and inf as null: the file is strict JSON."""
    if isinstance(v, dict):
        return {k: _nulls(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_nulls(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def main(quick: bool = False, json_path: str | None = None, ros: bool = True, rt: int = 0) -> int:
    r = run_all(quick, ros, rt)
    print(table(r))
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(_nulls(r), indent=2, default=float, allow_nan=False))
        print(f'wrote {json_path}')
    failed = [k for k in RIG_KEYS if 'error' in r.get(k, {})]
    for k in failed:
        print(f'fdtsmc bench: {k}: {r[k]["error"]}', file=sys.stderr)
    ok = all(math.isfinite(v) for v in r['controller_step_us'].values()) and not failed
    return 0 if ok else 1
