"""Tiers, the one rerun policy (a failure overlapping a measured host stall), ROS fixtures.

Tiers are pytest markers registered in setup.cfg and declared by each module's
``pytestmark`` (docs/testing.md): ``pure`` (in-process, deterministic, no wall clock),
``slow`` (the same, but long), ``ros`` (real processes, DDS, buses or threads against the
wall clock), ``hardware`` (a real rig). A module that declares none counts as ``ros``, so a
new test can never slip into the fast tier by omission; one that declares two is an error.

Reruns: only a ``ros`` test, only when it failed while the stall probe (test/host_stalls.py,
a process beside the tests) measured a host stall of at least 20 ms inside the test's own
run, at most once per test and ``STALL_RERUN_BUDGET`` times per pytest process. Every other
failure fails. The terminal summary lists each rerun with the stall that excused it.

Domains: each test module runs in a ROS_DOMAIN_ID of its own (``_module_domain``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import gc
import itertools
import os
from pathlib import Path
import random
import subprocess
import sys
import tempfile
import time

from _pytest.runner import runtestprotocol
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from host_stalls import THRESHOLD_S, Stall, is_ready, read_stalls  # noqa: E402

TIERS = ('pure', 'slow', 'ros', 'hardware')
# Reruns a whole pytest process may spend on stalled failures. The VM stops every process
# for 30-110 ms about every 120 s (docs/design/safety.md, Soak); the ros tier runs about 8
# minutes, so about four stalls land in it and far fewer inside a failing test's window.
STALL_RERUN_BUDGET = 3


@dataclass
class _StallPolicy:
    out: Path | None = None
    proc: subprocess.Popen[bytes] | None = None
    reruns: list[tuple[str, Stall, str]] = field(default_factory=list)
    refused: list[tuple[str, str]] = field(default_factory=list)
    untiered: list[str] = field(default_factory=list)

    def start(self) -> None:
        if self.proc is not None:
            return
        fd, name = tempfile.mkstemp(prefix='host-stalls-', suffix='.txt')
        os.close(fd)
        self.out = Path(name)
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name('host_stalls.py')), name],
            stdin=subprocess.DEVNULL,
        )
        os.environ['FDTSMC_STALL_PROBE_PID'] = str(self.proc.pid)  # for test_stall_policy
        deadline = time.monotonic() + 30.0  # a loaded host starts a Python slowly
        while not is_ready(self.out):  # measuring before the first ros test begins
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f'stall probe did not start (exit {self.proc.poll()})')
            time.sleep(0.01)

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.terminate()
            self.proc.wait(5)
        if self.out is not None:
            self.out.unlink(missing_ok=True)

    def stalls_within(self, t0: float, t1: float) -> list[Stall]:
        """The measured stalls overlapping [t0, t1] (none where no probe runs)."""
        if self.out is None:
            return []
        time.sleep(2 * THRESHOLD_S)  # a stall still in progress at t1 is written when it ends
        return [s for s in read_stalls(self.out) if s.overlaps(t0, t1)]

    def stall_within(self, t0: float, t1: float) -> Stall | None:
        """The longest measured stall overlapping [t0, t1], if any."""
        return max(self.stalls_within(t0, t1), key=lambda s: s.length, default=None)


_POLICY = _StallPolicy()


class _GcPauses:
    """The cyclic collector's pauses in this process (they hold the GIL: no thread runs).

    A full collection of a session's objects took 65 ms here, longer than the bridge's
    50 ms effort-stale limit, and a pause inside the pytest process is invisible to the
    stall probe beside it: a test's in-process 500 Hz stand-in publisher went silent and
    the bridge rightly faulted. So before each module that is not pure, while none of its
    processes runs yet, what is alive is collected once and frozen out of every later
    collection (`settle`); the longest pause a ros test saw is in the terminal summary.
    """

    def __init__(self) -> None:
        self.started = 0.0
        self.longest = 0.0
        self.over_20ms = 0
        self._settling = False
        self.in_ros_test = False  # only pauses inside a ros test's run count

    def __call__(self, phase: str, info: dict) -> None:
        if self._settling or not self.in_ros_test:
            return
        if phase == 'start':
            self.started = time.perf_counter()
            return
        took = time.perf_counter() - self.started
        self.longest = max(self.longest, took)
        self.over_20ms += took >= 0.020

    def settle(self) -> None:
        self._settling = True
        try:
            gc.collect()
            gc.freeze()
        finally:
            self._settling = False


_GC = _GcPauses()
gc.callbacks.append(_GC)


DOMAINS = 100  # ROS_DOMAIN_ID 1-100: below the ports of Linux's ephemeral range (>= 32768)
_module_count = itertools.count()
_BASE_DOMAIN = pytest.StashKey[int]()


def pytest_configure(config: pytest.Config) -> None:
    # A base domain per test session, so parallel sessions on one machine rarely meet.
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.Random(os.getpid()).randint(1, DOMAINS)))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    config.stash[_BASE_DOMAIN] = int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture(scope='module', autouse=True)
def _module_domain(request: pytest.FixtureRequest):
    """Each test module in a DDS domain of its own (as ament's domain_coordinator gives each test).

    A node an earlier module left on the graph (a SIGKILLed writer lingers until its DDS lease
    ends; a process still shutting down) must not count among this module's nodes: a CI run
    found 5 ``can_bridge`` nodes where its own launch had started one, and a publisher of
    ``/r1/joint_states`` with no node name beside the one its test started. Set before any
    of the module's fixtures (autouse, module scope), so its processes and rclpy contexts
    all read it; the session's base domain is restored after. A module that is not pure
    starts with the garbage collector settled (`_GcPauses`).
    """
    if not any(m.name in ('pure', 'slow') for m in request.node.iter_markers()):
        _GC.settle()
    base = request.config.stash[_BASE_DOMAIN]
    os.environ['ROS_DOMAIN_ID'] = str(1 + (base - 1 + next(_module_count)) % DOMAINS)
    yield
    os.environ['ROS_DOMAIN_ID'] = str(base)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        tiers = sorted({m.name for m in item.iter_markers() if m.name in TIERS})
        if len(tiers) > 1:
            raise pytest.UsageError(f'{item.nodeid}: more than one tier {tiers}')
        if not tiers:
            item.add_marker(pytest.mark.ros)
            module = item.nodeid.split('::', 1)[0]
            if module not in _POLICY.untiered:
                _POLICY.untiered.append(module)


def _failed(reports: list[pytest.TestReport]) -> bool:
    return any(r.failed for r in reports)


def _first_failure(reports: list[pytest.TestReport]) -> str:
    """The failed attempt's crash line, for the summary: a rerun must not hide what failed."""
    for r in reports:
        if r.failed:
            crash = getattr(r.longrepr, 'reprcrash', None)
            text = crash.message if crash is not None else str(r.longrepr)
            line = ' '.join(text.split())
            return line if len(line) <= 300 else line[:297] + '...'
    return ''


def _reset_for_rerun(item: pytest.Item) -> None:
    """Forget the failed attempt's fixture results so the rerun sets them up afresh."""
    for defs in item._fixtureinfo.name2fixturedefs.values():
        for fixturedef in defs:
            cached = getattr(fixturedef, 'cached_result', None)
            if cached is not None and cached[2] is not None:
                fixturedef.cached_result = None
                getattr(fixturedef, '_finalizers', []).clear()
    stack = item.session._setupstate.stack
    if item in stack:
        del stack[item]
    item._initrequest()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> bool | None:
    if item.get_closest_marker('ros') is None or item.config.option.usepdb:
        return None
    _POLICY.start()
    item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    t0 = time.monotonic()
    _GC.in_ros_test = True  # until the end of the rerun, if any
    reports = runtestprotocol(item, nextitem=nextitem, log=False)
    t1 = time.monotonic()
    if _failed(reports):
        stall = _POLICY.stall_within(t0, t1)
        if stall is None:
            _POLICY.refused.append((item.nodeid, 'no host stall measured in its run'))
        elif len(_POLICY.reruns) >= STALL_RERUN_BUDGET:
            _POLICY.refused.append(
                (item.nodeid, f'stall of {stall.length * 1e3:.0f} ms, but the budget is spent')
            )
        else:
            _POLICY.reruns.append((item.nodeid, stall, _first_failure(reports)))
            for report in reports:
                if report.failed:
                    report.outcome = 'rerun'  # type: ignore[assignment]
                item.ihook.pytest_runtest_logreport(report=report)
            _reset_for_rerun(item)
            reports = runtestprotocol(item, nextitem=nextitem, log=False)
    _GC.in_ros_test = False
    for report in reports:
        item.ihook.pytest_runtest_logreport(report=report)
    item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    return True


def pytest_report_teststatus(report: pytest.TestReport) -> tuple[str, str, str] | None:
    if report.outcome == 'rerun':
        return 'rerun', 'R', 'RERUN'
    return None


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    tr = terminalreporter
    if _POLICY.untiered:
        tr.write_line(
            'tier: no pytestmark in ' + ', '.join(_POLICY.untiered) + ' (run as ros)', yellow=True
        )
    if _POLICY.proc is None:
        return
    stalls = read_stalls(_POLICY.out) if _POLICY.out else []
    longest = max((s.length for s in stalls), default=0.0)
    tr.write_line(
        f'host stalls >= {THRESHOLD_S * 1e3:.0f} ms measured beside the ros tier: '
        f'{len(stalls)} (longest {longest * 1e3:.0f} ms); reruns {len(_POLICY.reruns)} '
        f'of {STALL_RERUN_BUDGET}'
    )
    tr.write_line(
        'garbage-collector pauses in the test process during ros tests: longest '
        f'{_GC.longest * 1e3:.1f} ms, {_GC.over_20ms} of 20 ms or more'
    )
    for nodeid, stall, why in _POLICY.reruns:
        tr.write_line(f'  rerun {nodeid}: failed across a {stall.length * 1e3:.0f} ms stall')
        tr.write_line(f'    first attempt: {why}')
    for nodeid, why in _POLICY.refused:
        tr.write_line(f'  not rerun {nodeid}: {why}')


def pytest_unconfigure(config: pytest.Config) -> None:
    _POLICY.stop()


@pytest.fixture
def host_stalls():
    """``between(t0, t1)``: the probe's measured stalls overlapping [t0, t1] (monotonic s).

    For a test whose figure is a rate over wall time: a VM pause stops every process at
    once, so its length is lost to any rate and says nothing about the code under test
    (docs/design/testing.md, "Load as real processes"). Empty where no probe runs.
    """
    return _POLICY.stalls_within


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for child processes that create ROS 2 contexts (same domain, loopback)."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture
def ros_node():
    """A plain rclpy node in this test process (the test runs inside the private namespace)."""
    rclpy = pytest.importorskip('rclpy')
    rclpy.init()
    node = rclpy.create_node(f'test_probe_{os.getpid()}')
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown()
