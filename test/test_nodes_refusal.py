"""No silent defaults, as a user meets them: a start that the params file misses is refused.

The shipped nodes exit non-zero with one line naming the file, the section and the fix
(issue 21). Each case is the real node process: a misspelt controller section, a launch that renames
the node (``-r __node:=``, what ``<node name=...>`` passes), a namespace the file's section
does not match, an unknown key. And the other way: the shipped rig file, and the same file
under a wildcard section, start and log where each value came from.
"""

from __future__ import annotations

import subprocess

import pytest
from rosproc import CONFIG, CONTROLLER, SIM

from fdtsmc_ros.runs.procs import node_command

pytestmark = pytest.mark.ros


def run_node(executable: str, *ros_args: str, timeout: float = 60.0):
    return subprocess.run(
        node_command(executable, list(ros_args)),
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def error_lines(proc) -> list[str]:
    return [line for line in proc.stderr.splitlines() if line.startswith('error:')]


def refused(proc) -> str:
    """The one error line of a refused start (exit 2, no traceback)."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert 'Traceback' not in proc.stderr, proc.stderr
    lines = error_lines(proc)
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_misspelt_controller_section(tmp_path) -> None:
    f = tmp_path / 'rig.yaml'
    f.write_text(
        (CONFIG / 'rig.yaml').read_text().replace('/**/fdtsmc_controller:', '/**/fdtsmc_controler:')
    )
    line = refused(run_node(CONTROLLER, '--params-file', str(f)))
    assert f'params file {f} has no section for node /fdtsmc_controller' in line
    assert "did you mean '/**/fdtsmc_controller' for section '/**/fdtsmc_controler'?" in line


def test_launch_renamed_node(tmp_path) -> None:
    line = refused(
        run_node(CONTROLLER, '--params-file', str(CONFIG / 'rig.yaml'), '-r', '__node:=ctl')
    )
    assert 'has no section for node /ctl' in line and 'fdtsmc_controller' in line


def test_namespace_the_section_does_not_match(tmp_path) -> None:
    f = tmp_path / 'ns.yaml'
    f.write_text('/r2/fdtsmc_controller:\n  ros__parameters:\n    u_max: 5.0\n')
    line = refused(run_node(CONTROLLER, '--params-file', str(f), '-r', '__ns:=/r1'))
    assert 'no section for node /r1/fdtsmc_controller' in line


def test_unknown_key_in_the_sim_section(tmp_path) -> None:
    f = tmp_path / 'sim.yaml'
    f.write_text('cartpole_sim:\n  ros__parameters:\n    physics_rate: 1000.0\n')
    line = refused(run_node(SIM, '--params-file', str(f)))
    assert "unknown parameter 'physics_rate'" in line
    assert "did you mean 'physics_rate_hz'" in line and str(f) in line


def test_wildcard_section_starts_and_logs_its_sources(tmp_path) -> None:
    """A '/**' section configures any node name: the renamed node starts on the file."""
    f = tmp_path / 'any.yaml'
    f.write_text(
        (CONFIG / 'rig.yaml')
        .read_text()
        .replace('/**/fdtsmc_controller:', '/**:', 1)
        .split('/**/mcap_recorder:')[0]
    )
    proc = subprocess.Popen(
        node_command(CONTROLLER, ['--params-file', str(f), '-r', '__node:=ctl']),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    try:
        seen = []
        for line in proc.stdout:
            seen.append(line)
            if 'parameters:' in line and 'defaults' in line:
                break
        text = ''.join(seen)
        assert f"from the '/**' section of {f}" in text, text
        assert 'u_max' in text.split(f"the '/**' section of {f} (")[1].split(')')[0]
    finally:
        proc.terminate()
        proc.wait(20)


def test_unwritable_can_log_is_refused_at_start(tmp_path) -> None:
    """A can_log whose directory is missing: one line at start, not a traceback at configure."""
    log = tmp_path / 'missing' / 'can.log'
    line = refused(
        run_node(
            'can_bridge_node', '--params-file', str(CONFIG / 'rig.yaml'), '-p', f'can_log:={log}'
        )
    )
    assert f'can_log {log}: directory {log.parent} does not exist' in line
