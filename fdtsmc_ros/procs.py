"""Start the package's nodes as child processes and stop them the way a user would (SIGINT)."""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys
from typing import IO

NODE_MODULES = {
    'sim_node': 'fdtsmc_ros.nodes.sim_node',
    'controller_node': 'fdtsmc_ros.nodes.controller_node',
    'recorder_node': 'fdtsmc_ros.nodes.recorder_node',
    'can_bridge_node': 'fdtsmc_ros.nodes.can_bridge_node',
    'player_node': 'fdtsmc_ros.nodes.player_node',
}


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_path: Path
    log: IO[str] = field(repr=False)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if not self.log.closed:
            self.log.close()
        return self.proc.returncode

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def output(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text()

    def tail(self, lines: int = 5) -> str:
        return '\n'.join(self.output().splitlines()[-lines:])


def start_node(executable: str, ros_args: list[str], log_dir: Path,
               env: dict[str, str] | None = None) -> Child:
    """Run ``python -m <module> --ros-args ...`` (what ``ros2 run`` runs), output to a log."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f'{executable}.log'
    log = open(log_path, 'w')
    environment = dict(os.environ if env is None else env)
    environment.setdefault('PYTHONUNBUFFERED', '1')
    cmd = [sys.executable, '-m', NODE_MODULES[executable], '--ros-args', *ros_args]
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=environment)
    return Child(executable, proc, log_path, log)
