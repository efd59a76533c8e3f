"""Start child processes (nodes, the CAN hub, the emulated drive) and stop them as a user would.

One place for it: ``fdtsmc demo``, ``fdtsmc hil``, the benchmarks and the tests all start
their processes here, each with its output in a log file, stopped by SIGINT then killed.
"""

from __future__ import annotations

from collections.abc import Callable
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
    'rig_node': 'fdtsmc_ros.nodes.rig_node',
    'player_node': 'fdtsmc_ros.nodes.player_node',
}


@dataclass
class Child:
    """A started child process with its log file, to stop as a user would (SIGINT, then kill)."""

    name: str
    proc: subprocess.Popen
    log_path: Path
    log: IO[str] = field(repr=False)

    def alive(self) -> bool:
        return self.proc.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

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

    def output(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text()

    def tail(self, lines: int = 5) -> str:
        return '\n'.join(self.output().splitlines()[-lines:])


def raise_priority() -> None:
    """SCHED_FIFO (priority 10) for a loop process, else nice -10, where permitted.

    On a shared 2-core machine the bus, drive, bridge and controller otherwise see 30-700 ms
    scheduling gaps, which trip the watchdogs; a rig would run them real-time too. All of
    them block between frames, and the kernel's RT throttling keeps 5 % for others.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return
    except (OSError, AttributeError):
        pass
    try:
        os.nice(-10)
    except OSError:
        pass


def start(
    name: str,
    cmd: list[str],
    log_dir: Path,
    *,
    env: dict[str, str] | None = None,
    stdin: bool = False,
    stdout_pipe: bool = False,
    preexec: Callable[[], None] | None = None,
    cwd: Path | None = None,
    new_session: bool = False,
) -> Child:
    """Run ``cmd`` with stderr (and stdout unless piped) to ``log_dir/<name>.log``.

    ``new_session`` keeps a terminal's Ctrl-C from reaching the child, so that its owner
    stops the children in its own order (``fdtsmc hil``: the drive last).
    """
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f'{name}.log'
    log = open(log_path, 'w')  # noqa: SIM115 - the child's stdout, closed by stop()
    environment = dict(os.environ if env is None else env)
    environment.setdefault('PYTHONUNBUFFERED', '1')
    proc = subprocess.Popen(
        cmd,
        env=environment,
        cwd=cwd,
        text=True,
        stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
        stdout=subprocess.PIPE if stdout_pipe else log,
        stderr=log if stdout_pipe else subprocess.STDOUT,
        preexec_fn=preexec,
        start_new_session=new_session,
    )
    return Child(name, proc, log_path, log)


def start_pty_hub(
    log_dir: Path,
    ports: int = 2,
    *,
    env: dict[str, str] | None = None,
    cwd: Path | None = None,
    new_session: bool = False,
    preexec: Callable[[], None] | None = raise_priority,
) -> tuple[Child, list[str]]:
    """The CAN bus here (``fdtsmc_ros.emulator.pty_hub``) and its ports' paths, in port order.

    SCHED_FIFO where permitted (``raise_priority``), as every loop process of the rig path.
    """
    hub = start(
        'pty_hub',
        [sys.executable, '-m', 'fdtsmc_ros.emulator.pty_hub', '--ports', str(ports)],
        log_dir,
        env=env,
        stdout_pipe=True,
        preexec=preexec,
        cwd=cwd,
        new_session=new_session,
    )
    paths = [hub.proc.stdout.readline().strip() for _ in range(ports)]
    if not all(p.startswith('/dev/') for p in paths):
        hub.stop()
        raise RuntimeError(f'pty hub did not start (ports {paths}): {hub.tail()}')
    return hub, paths


def node_command(executable: str, ros_args: list[str]) -> list[str]:
    """``python -m <module> --ros-args ...``: what ``ros2 run`` runs."""
    return [sys.executable, '-m', NODE_MODULES[executable], '--ros-args', *ros_args]


def start_node(
    executable: str,
    ros_args: list[str],
    log_dir: Path,
    env: dict[str, str] | None = None,
    name: str | None = None,
    preexec: Callable[[], None] | None = None,
    new_session: bool = False,
) -> Child:
    return start(
        name or executable,
        node_command(executable, ros_args),
        log_dir,
        env=env,
        preexec=preexec,
        new_session=new_session,
    )
