"""The README stays true to the code: Quick start shape, parameter tables, CI wiring."""
from __future__ import annotations

from pathlib import Path
import re

from fdtsmc_ros.core.config import CONTROLLER_PARAMS, SIM_PARAMS

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / 'README.md').read_text()


def test_quick_start_has_exactly_two_one_line_commands():
    section = README.split('## Quick start', 1)[1]
    block = re.search(r'```\n(.*?)```', section, re.S).group(1)
    lines = [line for line in block.splitlines() if line.strip()]
    assert lines == ['make demo', 'make test']


def test_ci_runs_the_readme_test_command_in_a_namespace():
    ci = (ROOT / '.ci' / 'run').read_text()
    assert 'Quick start' in ci and 'sed -n 2p' in ci
    assert "unshare -n sh -c 'ip link set lo up" in ci
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in ci
    make = (ROOT / 'Makefile').read_text()
    assert 'scripts/netns $(PY) -m pytest' in make


def test_every_node_parameter_is_documented():
    for p in (*CONTROLLER_PARAMS, *SIM_PARAMS):
        assert f'| `{p.name}` |' in README, p.name
