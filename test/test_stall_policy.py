"""The rerun policy itself: a rerun only for a ros test that failed across a measured stall.

An inner pytest runs this directory's conftest.py on tests that stop the stall probe (a
SIGSTOP of 150 ms is a host stall as the probe measures one) and then fail.
"""

from __future__ import annotations

from pathlib import Path
import shutil
import subprocess
import sys

import pytest

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent

INNER = """
import os, signal, time
from pathlib import Path
import pytest

pytestmark = pytest.mark.ros


def stall():
    pid = int(os.environ['FDTSMC_STALL_PROBE_PID'])
    os.kill(pid, signal.SIGSTOP)
    time.sleep(0.15)
    os.kill(pid, signal.SIGCONT)


@pytest.mark.parametrize('i', range(4))
def test_fails_once_across_a_stall(i):
    flag = Path(__file__).with_name(f'flag{i}')
    if not flag.exists():
        flag.touch()
        stall()
        raise AssertionError('first attempt')


def test_fails_without_a_stall():
    raise AssertionError('a real fault')
"""

INNER_PURE = """
import pytest
from test_inner import stall

pytestmark = pytest.mark.pure


def test_pure_is_never_rerun():
    stall()
    raise AssertionError('pure')
"""

INI = """[pytest]
markers =
    pure: p
    slow: s
    ros: r
    hardware: h
addopts = -p no:rerunfailures --strict-markers -p no:cacheprovider
"""


def test_only_stalled_ros_failures_rerun_within_the_budget(tmp_path: Path) -> None:
    for name in ('conftest.py', 'host_stalls.py'):
        shutil.copy(HERE / name, tmp_path / name)
    (tmp_path / 'test_inner.py').write_text(INNER)
    (tmp_path / 'test_pure_inner.py').write_text(INNER_PURE)
    (tmp_path / 'pytest.ini').write_text(INI)
    res = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:randomly', str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    out = res.stdout
    assert res.returncode == 1, out + res.stderr
    assert '3 failed, 3 passed, 3 rerun' in out, out
    assert 'not rerun test_inner.py::test_fails_without_a_stall: no host stall' in out, out
    assert 'not rerun test_inner.py::test_fails_once_across_a_stall[3]: stall of' in out, out
    assert 'budget is spent' in out and 'reruns 3 of 3' in out, out
    # each rerun names what its first attempt failed on
    assert out.count('first attempt: AssertionError: first attempt') == 3, out
    # the pure test stalled and failed too, and was not considered at all
    policy = out.split('host stalls')[1].split('short test summary')[0]
    assert 'test_pure_inner' not in policy and 'FAILED test_pure_inner.py' in out, out
