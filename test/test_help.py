"""Every node and command answers --help with what it takes, and exits 0."""

from __future__ import annotations

import subprocess
import sys

import pytest

from fdtsmc_ros.cli.main import SUBCOMMANDS
from fdtsmc_ros.runs.procs import NODE_MODULES

pytestmark = pytest.mark.ros

NODE_PARAMS = {
    'sim_node': ['x0', 'physics_rate_hz', 'pole_cpr'],
    'controller_node': ['lambda1', 'rate_hz', 'estimator', 'timer', 'rt_priority'],
    'recorder_node': ['topics', 'output', 'max_bag_size'],
    'can_bridge_node': ['interface', 'channel', 'pulley_radius'],
    'player_node': ['path', 'rate', 'loop'],
    # the bridge's table, then the controller's (test_rig_node: both node names)
    'rig_node': ['interface', 'channel', 'lambda1', 'rate_hz', 'timer'],
}


@pytest.mark.parametrize('executable', sorted(NODE_MODULES))
def test_node_help_lists_parameters(executable):
    res = subprocess.run(
        [sys.executable, '-m', NODE_MODULES[executable], '--help'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f'usage: {executable} [--ros-args')
    for name in NODE_PARAMS[executable]:
        assert f'\n  {name} ' in res.stdout, name


@pytest.mark.parametrize('command', sorted(SUBCOMMANDS))
def test_command_help(command):
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main', command, '--help'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f'usage: fdtsmc {command}')


def test_bare_fdtsmc_lists_commands():
    res = subprocess.run(
        [sys.executable, '-m', 'fdtsmc_ros.cli.main'], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2
    for command in SUBCOMMANDS:
        assert command in res.stdout
