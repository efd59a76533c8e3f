"""Only the controller drives the motor; disarm/e-stop at once; the stall policy (real path).

Processes as in test_can_bridge (pty hub, emulated ODrive, can_bridge_node), plus effort
publishers in processes of their own (test/effort_pub.py): a rogue, and a controller that
can be SIGKILLed. This test process publishes effort as "the controller" otherwise. Times
are CLOCK_MONOTONIC, shared by every process: from the rogue's first publish, the kill,
the service call or the SIGCONT, to the emulator's event of the motor axis entering IDLE.
The drive's own watchdog is set to 0.2 s here, so that the stall tests see the bridge's
policy and not the drive's last line.

The drive's own watchdog can expire before the fault under test: while a test's publisher
process starts (its Python start-up at this process's real-time priority, a DDS
participant joining), the bridge stopped polling the disarmed drive past 0.2 s, at 4-5 of
13 such spawns in a run of the module (CI of d17ac35: two arms refused on
WATCHDOG_TIMER_EXPIRED). Seen: the bridge's own loop blocked 270-335 ms with a probe at
the loop's priority quiet (the Fast DDS shared-memory block of docs/design/reliability.md,
"A publish that blocks"), or the whole loop held by the start-up. `arm_steadily` then
arms again, as an operator would, once, and only when a measured stall explains the
expiry.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from host_stalls import THRESHOLD_S, Stall, is_ready, read_stalls
import pytest
from rosproc import ROOT
from test_can_bridge import LIMIT, Rig, level, running_rig

from fdtsmc_ros.runs.procs import raise_priority

rclpy = pytest.importorskip('rclpy')
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from fdtsmc_ros.nodes.common import reliable_qos  # noqa: E402

pytestmark = pytest.mark.ros

PUB = str(Path(__file__).resolve().parent / 'effort_pub.py')
ACT_LIMIT = 0.020
#: Effort younger than this is being sent (the bridge's stale limit: 25 periods, 50 ms).
EFFORT_FRESH_MS = 50.0
ROGUE_WORDS = ('second publisher', 'publishers matched', 'out of sequence')
#: The emulator's plant events' period here (test_can_bridge.Rig: --plant-events 0.01).
PLANT_EVENT_S = 0.01
#: A SIGSTOP lands this long after kill() at most (the stopped time can fall short by it).
SIGNAL_MS = 5.0
#: The bridge's /diagnostics period (config/rig.yaml diagnostics_period).
DIAG_PERIOD_S = 0.5
#: The emulated drive's own watchdog here (test_can_bridge.Rig: --watchdog-timeout).
DRIVE_WATCHDOG_S = 0.2
#: The bridge's warning for a stall of its loop (can.bridge BridgeRunner._stalled), in a
#: ROS log line: its stamp (system clock) and the length.
BRIDGE_STALL_LOG = re.compile(r'\[(\d+\.\d+)\] \[[^]]+\]: bridge stalled (\d+(?:\.\d+)?) ms \(host')


class EffortProcess:
    """test/effort_pub.py as a child: ``first`` is its first publish (CLOCK_MONOTONIC)."""

    def __init__(self, env, value: float, rate: float, *flags: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, PUB, str(value), str(rate), *flags],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=ROOT,
        )
        assert self.proc.stdout.readline().strip() == 'ready'
        self.first: float | None = None
        if '--wait' not in flags:
            self._read_first()

    def go(self) -> None:
        self.proc.stdin.write('\n')
        self.proc.stdin.flush()
        self._read_first()

    def _read_first(self) -> None:
        line = self.proc.stdout.readline().split()
        assert line and line[0] == 'first', line
        self.first = float(line[1])

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.proc.wait(5)


@pytest.fixture(scope='module')
def loop_stalls(tmp_path_factory) -> Iterator[Callable[[float, float], list[Stall]]]:
    """`loop_priority_probe` for the module, started before any rig's processes."""
    with loop_priority_probe(tmp_path_factory.mktemp('loop_stalls')) as within:
        yield within


@pytest.fixture(
    scope='module',
    params=(('0.5', False), ('0.6', False), ('0.5', True)),
    ids=('0.5', '0.6', '0.5-composed'),
)
def rig(tmp_path_factory, request, loop_stalls):
    """One rig per firmware generation (the bridge detects it), and the composed rig_node.

    Composed (issue 24): the bridge and the controller in one process; the controller there
    (pole hanging, so not engaged: 0 N each tick) is the effort's one writer, and the
    efforts this process would set are not sent. ``rig.loop_stalls``: the module's
    loop-priority probe, for `arm_steadily`.
    """
    firmware, composed = request.param
    logdir = tmp_path_factory.mktemp('can_bridge_safety')
    log = logdir / 'can.log'
    params = (f'can_log:={log}',)
    with running_rig(
        logdir, firmware, drive_watchdog=DRIVE_WATCHDOG_S, bridge_params=params, composed=composed
    ) as r:
        r.can_log = log
        r.loop_stalls = loop_stalls
        yield r


def _watchdog_expiries(rig: Rig) -> list[tuple[int, float, float]]:
    """(node, t, cleared): each time the emulated drive's own watchdog expired on an axis.

    From its state events (every change of an axis's error is one): from one that set
    WATCHDOG_TIMER_EXPIRED to the one that cleared it (inf: still set).
    """
    open_at: dict[int, float] = {}
    out = []
    for e in rig.snapshot():
        if e.get('event') == 'state':
            n, has = e['node'], 'WATCHDOG_TIMER_EXPIRED' in e['error']
            if has and n not in open_at:
                open_at[n] = e['t']
            elif not has and n in open_at:
                out.append((n, open_at.pop(n), e['t']))
    return out + [(n, t, math.inf) for n, t in open_at.items()]


def _bridge_stalls(rig: Rig) -> list[Stall]:
    """The bridge loop's own stalls from its log ('bridge stalled 334.8 ms (host load?)').

    Each is logged when it ends, stamped with the system clock (ROS time), so its end here is
    the stamp moved to CLOCK_MONOTONIC (a little late: the log's own delay).
    """
    to_monotonic = time.time() - time.monotonic()
    return [
        Stall(end - float(ms) / 1e3, end)
        for stamp, ms in BRIDGE_STALL_LOG.findall(rig.bridge_output())
        for end in (float(stamp) - to_monotonic,)
    ]


def _covered(stalls: list[Stall], t0: float, t1: float) -> float:
    """How much of [t0, t1] the union of ``stalls`` covers, s."""
    total, reach = 0.0, t0
    for st in sorted(stalls, key=lambda st: st.start):
        start, end = max(st.start, reach), min(st.end, t1)
        if end > start:
            total += end - start
            reach = end
    return total


def expiry_explanation(rig: Rig, t_exp: float | None) -> tuple[str | None, str]:
    """(why, what was seen): why the drive's own watchdog expired at ``t_exp``, or None.

    It expires after DRIVE_WATCHDOG_S in which the drive handled no frame; the bridge polls
    it every 2 ms, disarmed too. So the expiry is explained only when measured stalls of
    the polling chain cover that interval before it (to the probes' resolution,
    THRESHOLD_S): of the loop-priority probe (the whole loop held), of the emulator (a gap
    in its plant events, less their period: it handled no frame), of the bridge's own loop
    as it logs it (seen here: 270-335 ms while a new participant was discovered, the loop
    probe quiet: the Fast DDS shared-memory block of docs/design/reliability.md); under
    load, several shorter ones of each, so their union counts. ``t_exp`` None (no expiry):
    not explained.
    """
    if t_exp is None:
        return None, "the emulated drive's own watchdog did not expire"
    t0, t1 = t_exp - DRIVE_WATCHDOG_S - THRESHOLD_S, t_exp + THRESHOLD_S
    sources = {
        'loop-priority host stalls': rig.loop_stalls(t0, t1),
        'emulator delays': [
            Stall(g.start + PLANT_EVENT_S, g.end) for g in _emulator_gaps(rig, t0, t1)
        ],
        'bridge loop stalls (its log)': [s for s in _bridge_stalls(rig) if s.overlaps(t0, t1)],
    }
    unfed = (t_exp - DRIVE_WATCHDOG_S, t_exp)
    covered = _covered([st for v in sources.values() for st in v], *unfed)
    seen = f'drive watchdog expired at {t_exp:.3f}; ' + '; '.join(
        f'{k}: ' + (', '.join(f'{st.length * 1e3:.0f} ms' for st in v) or 'none')
        for k, v in sources.items()
    )
    seen += f'; together {covered * 1e3:.0f} of its {DRIVE_WATCHDOG_S * 1e3:.0f} ms'
    if covered < DRIVE_WATCHDOG_S - THRESHOLD_S:
        return None, seen
    return ', '.join(k for k, v in sources.items() if _covered(v, *unfed) > 0.0), seen


def _refused_on_expiry(rig: Rig, message: str, t_call: float, t_answer: float) -> float | None:
    """The expiry an arm refusal names ('axis error present: node 1: WATCHDOG_TIMER_EXPIRED').

    One the drive still had when the arm was asked for (its Clear_Errors comes first, but a
    heartbeat sent before the drive handled it can be read after), or that came while
    arming: the last such on that node. None for any other refusal, or if the drive's
    error was cleared before the call and not set again.
    """
    named = re.search(r'axis error present: node (\d+): WATCHDOG_TIMER_EXPIRED$', message)
    if named is None:
        return None
    node = int(named.group(1))
    return max(
        (
            t
            for n, t, cleared in _watchdog_expiries(rig)
            if n == node and t <= t_answer and cleared >= t_call
        ),
        default=None,
    )


def arm_steadily(rig: Rig, effort: float | None, hold: float = 0.3) -> float:
    """Rig.arm_steadily as an operator arms; returns the arm time.

    An arm refused on the drive's own watchdog expiry, or a trip in the ``hold`` s after
    arming with the drive's watchdog expired in it, that `expiry_explanation` explains is
    taken as an operator would: arming again clears the drive's errors (Clear_Errors comes
    first in the arming frames), once. Any other refusal or trip, or a second one, fails
    the test (a trip: unless the suite's rerun policy finds a host stall in its run).
    ``effort`` None: this process publishes none (another process is the controller).
    """
    recovered = None
    while True:
        rig.control('home')  # re-centre the cart at rest
        if effort is not None:
            rig.effort = effort
        time.sleep(0.1)
        t_call = time.monotonic()
        ok, message = rig.call('arm')
        if ok:
            assert rig.wait(lambda: rig.motor_state() == 'CLOSED_LOOP_CONTROL', 1.0, 'armed')
            t0 = time.monotonic()
            time.sleep(hold)
            if rig.steady_since(t0):
                return t0
            what = 'a watchdog tripped before the fault under test'
            t_exp = min((t for _, t, _ in _watchdog_expiries(rig) if t >= t_call), default=None)
        else:
            what = message
            t_exp = _refused_on_expiry(rig, message, t_call, time.monotonic())
        why, seen = expiry_explanation(rig, t_exp)
        assert why is not None and recovered is None, f'{what} ({seen}; before: {recovered})'
        recovered = f'{what}: {why}'
        print(f'{what}, explained by {why} ({seen}): armed again, which clears the error')


def _torques_since(rig: Rig, t0: float) -> list[float]:
    return [e['torque'] for e in rig.snapshot() if e.get('event') == 'plant' and e['t'] >= t0]


def test_rig_latency_from_the_bridges_own_log(rig: Rig) -> None:
    """from_candump on the real log: this process's 500 Hz effort, one torque per arrival."""
    if rig.firmware != '0.5':
        pytest.skip('bench.rig_latency reads 0.5 count replies (Get_Encoder_Count) only')
    import can

    from fdtsmc_ros.bench.rig_latency import analyse

    arm_steadily(rig, effort=0.05)
    time.sleep(1.0)
    ok, _ = rig.call('disarm')
    assert ok
    time.sleep(0.5)  # the log writer's buffer reaches the file
    r = analyse(can.CanutilsLogReader(str(rig.can_log)))
    s = r.summary()
    print(f'bridge log: {s}, torques {r.torques}, samples {r.samples}')
    # about 500 a second while armed (this process's effort); 200 composed (the law's rate)
    assert r.torques > (200 if rig.composed else 300)
    assert s['n'] > 150 and 0.0 < s['p50_us'] < 2000.0  # newest sample: under a poll period
    assert r.samples > r.torques  # polled all along, armed only part of the time


def _value(st, key: str) -> str | None:
    return next((kv.value for kv in st.values if kv.key == key), None)


def _bridge_sees_one_writer(rig: Rig, timeout: float, what: str, sending: bool = True) -> None:
    """Wait until the bridge's /diagnostics, newer than now, show one effort writer, sending.

    The bridge's own view (the graph and its DDS reader's matches), which arming checks: a
    writer SIGKILLed earlier stays there until its DDS lease ends (about 20 s), whatever
    this process's graph shows. One writer is not enough: on a rerun the one may be that
    dead writer while the new one is not yet discovered (CI of 6ae534a: armed on it,
    "effort commands stale (1165 ms)"), so with ``sending`` its effort must be fresh too,
    younger than EFFORT_FRESH_MS.
    """
    t0 = time.monotonic()
    rig.wait(
        lambda: any(
            t > t0
            and _value(st, 'effort_writers') == '1'
            and _value(st, 'effort_writers_matched') == '1'
            and (not sending or float(_value(st, 'effort_age_ms') or 'inf') < EFFORT_FRESH_MS)
            for t, st in list(rig.diags)
        ),
        timeout,
        what,
    )


def _quiet_graph(rig: Rig, timeout: float = 10.0) -> None:
    """Wait until only this process's publisher is left on the effort topic."""
    _bridge_sees_one_writer(rig, timeout, 'the rogue gone from the graph', sending=False)


def test_a_second_publisher_while_armed_faults_within_100ms(rig: Rig) -> None:
    rogue = EffortProcess(rig.env, 5.0, 500.0, '--wait')  # its start-up load comes first
    try:  # a failed arm must stop it too: left, it publishes on after this run
        arm_steadily(rig, effort=0.05)
        rogue.go()
        ev = rig.motor_idle_after(rogue.first - 0.05, timeout=2.0)
        took = ev['t'] - rogue.first
        st = rig.error_diag_after(rogue.first - 0.05, '', timeout=2.0)
        print(f'rogue: first publish to IDLE {took * 1e3:.1f} ms; /diagnostics: {st.message}')
        assert took < LIMIT, took
        assert any(w in st.message for w in ROGUE_WORDS), st.message
        assert ev['input_torque'] == 0.0 and ev['torque'] == 0.0
        # the rogue's 5 N (0.0625 Nm) never reached the motor
        assert max(abs(t) for t in _torques_since(rig, rogue.first - 0.05)) < 0.05 * 0.0125 + 1e-9
        ok, message = rig.call('arm')  # and arming is refused while it is there
        assert not ok and 'exactly one (the controller)' in message and '2 publishers' in message
    finally:
        rogue.stop()
    _quiet_graph(rig)


def test_arming_refused_while_a_publisher_that_cannot_match_is_on_the_graph(rig: Rig) -> None:
    rogue = EffortProcess(rig.env, 0.0, 100.0, '--best-effort')  # never matched (reliable sub)
    try:
        t0 = time.monotonic()  # the bridge's own view (discovery is pairwise), not ours
        rig.wait(
            lambda: any(
                t > t0 and _value(st, 'effort_writers') == '2' for t, st in list(rig.diags)
            ),
            10.0,
            "the rogue on the bridge's graph",
        )
        rig.effort = 0.0
        time.sleep(0.1)
        ok, message = rig.call('arm')
        assert not ok and '2 publishers on /effort_controller/commands (1 matched)' in message
        assert rig.motor_state() == 'IDLE'
    finally:
        rogue.stop()
    _quiet_graph(rig)


def test_a_publisher_that_cannot_match_appearing_while_armed_faults(rig: Rig) -> None:
    """Only the periodic graph check can see it: it never delivers a message to the gate.

    Composed, that check runs in the bus thread between samples (nodes.can_bridge_node,
    `_between_samples`); with two processes, in the command thread's timer.
    """
    # its start-up load first; the publisher (never matched: reliable sub) after the go
    rogue = EffortProcess(rig.env, 0.0, 100.0, '--best-effort', '--wait')
    try:  # a failed arm must stop it too: left, it publishes on after this run
        arm_steadily(rig, effort=0.0)
        rogue.go()
        ev = rig.motor_idle_after(rogue.first - 0.05, timeout=10.0)  # discovery, one period
        st = rig.error_diag_after(rogue.first - 0.05, 'second publisher', timeout=2.0)
        print(f'unmatched rogue: first publish to IDLE {(ev["t"] - rogue.first) * 1e3:.1f} ms')
        assert 'while armed (graph: 2, matched: 1' in st.message, st.message
        assert ev['input_torque'] == 0.0 and ev['torque'] == 0.0
    finally:
        rogue.stop()
    _quiet_graph(rig)


@pytest.mark.parametrize('kind', ['disarm', 'estop'])
def test_disarm_and_estop_act_within_20ms_even_during_arming(rig: Rig, kind: str) -> None:
    client, arm = rig.clients[kind], rig.clients['arm']
    assert client.wait_for_service(timeout_sec=10.0)
    rig.control('home')
    rig.effort = 0.0
    time.sleep(0.1)
    caught = None
    for _ in range(5):
        n = len(rig.snapshot())
        arm_future = arm.call_async(Trigger.Request())
        rig.wait(
            lambda n=n: any(
                e.get('event') == 'state' and e['node'] == 0 and e['to'] == 'CLOSED_LOOP_CONTROL'
                for e in rig.snapshot()[n:]
            ),
            2.0,
            'the drive in closed loop',
        )
        t_call = time.monotonic()
        future = client.call_async(Trigger.Request())
        ev = rig.motor_idle_after(t_call, timeout=1.0)
        rig.wait(lambda f=future, a=arm_future: f.done() and a.done(), 3.0, 'both answers')
        took = ev['t'] - t_call
        if not arm_future.result().success:  # the call landed while arming
            caught = took
            break
        print(f'{kind}: arm confirmed before the call landed ({took * 1e3:.1f} ms); again')
        time.sleep(0.3)
    assert caught is not None, 'never caught the bridge while arming'
    print(f'{kind} during arming: call to IDLE {caught * 1e3:.1f} ms')
    assert caught < ACT_LIMIT, caught
    assert future.result().success
    if kind == 'estop':
        rig.control('recover')
        time.sleep(0.2)


def _stop_bridge_for(rig: Rig, seconds: float) -> float:
    os.kill(rig.bridge.pid, signal.SIGSTOP)
    time.sleep(seconds)
    os.kill(rig.bridge.pid, signal.SIGCONT)
    return time.monotonic()


@contextmanager
def loop_priority_probe(workdir: Path) -> Iterator[Callable[[float, float], list[Stall]]]:
    """The host stall probe at the loop processes' priority (SCHED_FIFO), beside a test.

    Yields ``within(t0, t1)``: its stalls (>= THRESHOLD_S) overlapping [t0, t1]. Not the
    suite's probe (conftest.py), which runs at the test process's priority: under
    ``nice -n 19`` on this shared host that one measured 57 stalls in 28 s, so one of its
    stalls somewhere in a stop's 0.4 s would explain a trip by chance (`trip_explanation`
    takes it only in the interval the trip's reason names). One the loop's priority cannot
    run through is a stall the bridge, hub and emulator shared (as ``fdtsmc bench`` measures).
    """
    out = workdir / f'loop-stalls-{time.monotonic_ns()}.txt'
    probe = subprocess.Popen(
        [sys.executable, '-m', 'fdtsmc_ros.bench.host_stalls', str(out)],
        stdin=subprocess.DEVNULL,
        preexec_fn=raise_priority,
    )
    try:
        deadline = time.monotonic() + 30.0  # a loaded host starts a Python slowly
        while not is_ready(out):
            assert probe.poll() is None and time.monotonic() < deadline, 'probe did not start'
            time.sleep(0.01)

        # refused SCHED_FIFO (no CAP_SYS_NICE), it runs at normal priority and stalls as the
        # test's own work does: then its stalls explain nothing (raise_priority only warns)
        at_loop_priority = os.sched_getscheduler(probe.pid) == os.SCHED_FIFO

        def within(t0: float, t1: float) -> list[Stall]:
            time.sleep(2 * THRESHOLD_S)  # a stall still in progress at t1 is written at its end
            assert probe.poll() is None, 'the probe died: its silence would explain nothing'
            if not at_loop_priority:
                return []
            return [s for s in read_stalls(out) if s.overlaps(t0, t1)]

        yield within
    finally:
        probe.terminate()
        probe.wait(5)


def _emulator_gaps(rig: Rig, t0: float, t1: float) -> list[Stall]:
    """The emulator's own delays in [t0, t1]: its plant events (every 10 ms) THRESHOLD_S late.

    Each is stamped by the emulator's loop when it runs (emulator_runner), so a gap is a
    time the emulated drive did not answer, whatever the bridge did.
    """
    ts = [e['t'] for e in rig.snapshot() if e.get('event') == 'plant']
    return [
        Stall(a, b)
        for a, b in zip(ts, ts[1:])
        if b - a > PLANT_EVENT_S + THRESHOLD_S and Stall(a, b).overlaps(t0, t1)
    ]


#: The longest a timing fault's evidence can be missing before it trips, where its reason
#: names no age: the heartbeat timeout (config/rig.yaml heartbeat_timeout), the longest.
LONGEST_TIMEOUT_S = 0.25


def fault_window(reason: str) -> float:
    """How long before a bridge fault its evidence was missing: the age its reason gives, s.

    'effort commands stale: last 50.1 ms ago', 'bridge stalled 135 ms', 'heartbeat lost:
    ... 260 ms ago', 'drive silent: ... for 52.0 ms': the first figure in ms. The drive's
    own watchdog names none: then the longest timeout.
    """
    age = re.search(r'(\d+(?:\.\d+)?) ms', reason)
    return float(age.group(1)) / 1e3 if age else LONGEST_TIMEOUT_S


def trip_explanation(
    message: str,
    stop_s: float,
    loop_stalls: list[Stall],
    emulator_gaps: list[Stall],
    host_stalls: list[Stall],
) -> str | None:
    """Why a trip during a ridden-through stop is not the policy's failure, or None.

    - composed, the stop landed inside the controller's tick: the tick's own budget names a
      hold at least as long as the stop (bridge.py BridgeRunner: from inside the process a
      stop in the tick is a slow tick, by design);
    - a stall the loop-priority probe measured in the trip's window (every loop process was
      held, not the bridge alone);
    - the emulated drive's own delay in that window (it did not answer the bridge's polls);
    - the bridge stalled longer than the stop, past a ride-through the stop alone was
      within, by an excess the suite's probe (at the test's priority, where the bridge's
      threads started before its realtime run and can hold the GIL) measured in the window,
      to its resolution (THRESHOLD_S). Seen here: 'bridge stalled 413 ms' from a 78 ms
      stop, the suite's probe held 914 ms meanwhile;
    - for the same reason, a timeout past its limit ('encoder replies stale: node 0 last
      count 70.3 ms ago (limit 50 ms)', seen composed) while the suite's probe was held.

    ``host_stalls``: the suite probe's, in the interval the reason says its evidence was
    missing (`fault_window`), not the whole stop: that probe is held often on this host.
    """
    held = re.search(r'was held (\d+) ms in the controller tick', message)
    if held and int(held.group(1)) >= stop_s * 1e3 - SIGNAL_MS:
        return f'the stop landed in the controller tick (held {held.group(1)} ms)'
    if loop_stalls:
        return f'a loop-priority host stall of {max(s.length for s in loop_stalls) * 1e3:.0f} ms'
    if emulator_gaps:
        return f'the emulator delayed {max(s.length for s in emulator_gaps) * 1e3:.0f} ms'
    longest = max((s.length for s in host_stalls), default=0.0)
    stalled = re.search(r'bridge stalled (\d+) ms, more than stall_ride_through (\d+) ms', message)
    if stalled and host_stalls:
        total, limit = int(stalled.group(1)) / 1e3, int(stalled.group(2)) / 1e3
        excess = total - stop_s
        # the stop alone was within the policy; what the host added pushed it past
        if stop_s <= limit and longest >= excess - THRESHOLD_S:
            return f'stalled {excess * 1e3:.0f} ms past the stop; host stall {longest * 1e3:.0f} ms'
    if host_stalls and re.search(r' ms ago \(limit \d+ ms\)|^drive silent', message):
        return f'a timeout while the suite probe was held {longest * 1e3:.0f} ms'
    return None


def test_a_78ms_stall_of_the_bridge_rides_through(rig: Rig, tmp_path: Path, host_stalls) -> None:
    """Five SIGSTOPs of 78 ms while armed: no trip that is not explained.

    Without the policy every one trips (50 ms timeouts; test/stall_probe.py measured 3 of 3
    at 60 ms and more). On the shared 2-core machine the emulator and hub are processes too,
    and their own delays after the SIGCONT were seen to trip one or two of five; composed,
    a stop that lands in the controller's tick trips by design. Each trip must be one of
    those, measured beside it (`trip_explanation`); any other fails the test.
    """
    stop_s = 0.078
    trips: list[tuple[str, str | None]] = []
    with loop_priority_probe(tmp_path) as loop_stalls:
        arm_steadily(rig, effort=0.05)
        for _ in range(5):
            if rig.motor_state() != 'CLOSED_LOOP_CONTROL':
                arm_steadily(rig, effort=0.05)
            t_stop = time.monotonic()
            _stop_bridge_for(rig, stop_s)
            time.sleep(0.3)
            seen = [(t, st) for t, st in list(rig.diags) if t >= t_stop and level(st) == 2]
            if seen:
                t_trip, st = seen[0]
                why = trip_explanation(
                    st.message,
                    stop_s,
                    loop_stalls(t_stop, t_trip),
                    _emulator_gaps(rig, t_stop, t_trip),
                    host_stalls(t_trip - fault_window(st.message) - THRESHOLD_S, t_trip),
                )
                trips.append((st.message, why))
    # counted after the last stop: a status published a diagnostics period after it
    t_last = time.monotonic()
    st = rig.wait(
        lambda: next((st for t, st in list(rig.diags) if t > t_last + DIAG_PERIOD_S), None),
        2.0 + DIAG_PERIOD_S,
        'diagnostics after the last stop',
    )
    values = {kv.key: kv.value for kv in st.values}
    print(
        f'5 SIGSTOPs of 78 ms: trips {trips}; host_stalls {values["host_stalls"]}, max '
        f'{values["host_stall_max_ms"]} ms'
    )
    assert all(why is not None for _, why in trips), trips
    assert int(values['host_stalls']) >= 5 and float(values['host_stall_max_ms']) > 70
    if rig.composed:  # no separate controller to silence: test_rig_node's drill and kill
        return
    # the policy does not blind the watchdogs: the controller gone still trips at 50 ms
    if rig.motor_state() != 'CLOSED_LOOP_CONTROL':
        arm_steadily(rig, effort=0.05)
    rig.effort = None
    time.sleep(0.01)
    ev = rig.motor_idle_after(rig.last_effort_at)
    assert 0.045 < ev['t'] - rig.last_effort_at < LIMIT
    rig.effort = 0.0


def test_a_stall_beyond_the_ride_through_trips_on_resume(rig: Rig) -> None:
    arm_steadily(rig, effort=0.05)
    t_cont = _stop_bridge_for(rig, 0.17)  # 170 ms: > 100 + 50 ms, < the drive's 0.2 s
    ev = rig.motor_idle_after(t_cont - 0.3, timeout=1.0)
    # composed: a stop that lands inside the controller's tick holds the bus thread there,
    # and the tick's own budget (50 ms) names it (can.bridge BridgeRunner.sample_budget)
    st = rig.error_diag_after(t_cont - 0.3, '', timeout=1.0)
    said = ('more than stall_ride_through',) + (('in the controller tick',) if rig.composed else ())
    assert any(w in st.message for w in said), st.message
    print(f'170 ms stall: SIGCONT to IDLE {(ev["t"] - t_cont) * 1e3:.1f} ms; {st.message}')
    assert ev['t'] - t_cont < LIMIT
    assert level(st) == 2
    rig.effort = 0.0
    time.sleep(0.2)


def test_controller_crash_while_a_rogue_starts_ends_idle_within_100ms(rig: Rig) -> None:
    """The issue's probe: a 0 N stream from another process kept a crashed controller armed."""
    if rig.composed:
        pytest.skip('composed: no controller process to kill (test_rig_node: drill and kill)')
    rig.effort = None
    time.sleep(0.02)
    rig.node.destroy_publisher(rig.pub)
    controller = EffortProcess(rig.env, 0.05, 200.0)
    rogue = EffortProcess(rig.env, 0.0, 500.0, '--wait')
    try:
        # a controller SIGKILLed by an earlier run of this test lingers until its lease ends
        _bridge_sees_one_writer(rig, 40.0, 'the bridge seeing only the controller')
        arm_steadily(rig, effort=None)  # the controller process's effort
        t_kill = time.monotonic()
        controller.proc.kill()  # SIGKILL: its DDS writer lingers
        rogue.go()  # and a 0 N stream starts at once
        ev = rig.motor_idle_after(t_kill, timeout=2.0)
        took = ev['t'] - t_kill
        st = rig.error_diag_after(t_kill, '', timeout=2.0)
        print(f'controller crash + rogue: kill to IDLE {took * 1e3:.1f} ms; {st.message}')
        assert took < LIMIT, took
        assert ev['input_torque'] == 0.0
        time.sleep(0.5)  # the rogue's stream re-arms nothing
        assert rig.motor_state() == 'IDLE'
    finally:
        controller.stop()
        rogue.stop()
        rig.pub = rig.node.create_publisher(
            Float64MultiArray, '/effort_controller/commands', reliable_qos()
        )
    # last in the module: the SIGKILLed writer stays on the graph until its DDS lease ends
