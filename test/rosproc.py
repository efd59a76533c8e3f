"""Start package nodes as real processes for tests, and stop them the way a user would."""
from __future__ import annotations

from contextlib import contextmanager
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'


class NodeProcess:
    def __init__(self, module: str, ros_args: list[str], env: dict[str, str] | None = None):
        self.module = module
        self.log = tempfile.NamedTemporaryFile('w+', prefix=module.rsplit('.', 1)[-1] + '-',
                                               suffix='.log', delete=False)
        cmd = [sys.executable, '-m', module]
        if ros_args:
            cmd += ['--ros-args', *ros_args]
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT,
                                     env=env or dict(os.environ), cwd=ROOT)
        self.returncode: int | None = None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.returncode = self.proc.returncode
        return self.returncode

    def output(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text()


@contextmanager
def nodes(*specs: tuple[str, list[str]]):
    """Run several nodes; stop them all (SIGINT) on exit, in reverse order."""
    procs = [NodeProcess(m, a) for m, a in specs]
    try:
        yield procs
    finally:
        for p in reversed(procs):
            p.stop()


def spin_until(node, predicate, timeout: float) -> bool:
    """Spin an rclpy node until predicate() is true or timeout seconds pass."""
    import rclpy
    end = time.monotonic() + timeout
    while True:
        left = end - time.monotonic()
        if left <= 0:
            return False
        rclpy.spin_once(node, timeout_sec=min(0.02, left))
        if predicate():
            return True


def spin_for(node, seconds: float) -> None:
    spin_until(node, lambda: False, seconds)


SIM = 'fdtsmc_ros.nodes.sim_node'
CONTROLLER = 'fdtsmc_ros.nodes.controller_node'
RECORDER = 'fdtsmc_ros.nodes.recorder_node'
