"""The composed rig's pieces without processes: its loop's instants and its parameter check."""

from __future__ import annotations

import pytest

from fdtsmc_ros.nodes.common import StartupError, check_all_given_names, nodes_main

pytestmark = pytest.mark.pure


def test_each_control_instant_is_served_by_the_first_sample_after_it() -> None:
    from fdtsmc_ros.nodes.controller_node import BridgeClockedLoop

    loop = BridgeClockedLoop(200.0)  # the law's 200 Hz on the bridge's 500 Hz samples
    samples = [k * 0.002 for k in range(500)]  # 1 s: instants 0 ... 0.995
    ticks = [t for t in samples if loop.due(t)]
    assert len(ticks) == 200  # one per instant, none twice
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert min(gaps) == pytest.approx(0.004) and max(gaps) == pytest.approx(0.006)
    # never more than a quarter period before its instant (INSTANT_LEAD)
    assert all(t >= 0.005 * k - 0.00125 - 1e-12 for k, t in enumerate(ticks))
    assert loop.stats.periods().size == 199


def test_a_silence_skips_the_missed_instants_instead_of_bunching_ticks() -> None:
    from fdtsmc_ros.nodes.controller_node import BridgeClockedLoop

    loop = BridgeClockedLoop(200.0)
    assert loop.due(0.0)
    assert loop.due(0.1)  # 100 ms without a sample: one tick, the missed instants counted
    assert loop.stats.overruns == 19  # 0.010 ... 0.100
    assert not loop.due(0.102)  # the next instant is 0.105, not one of the missed ones
    assert loop.due(0.104)  # within a quarter period of it
    loop.stop()
    assert not loop.due(0.2)


CONTROLLER = {'rate_hz': 'rate', 'u_max': 'force limit', 'realtime': 'rt'}
BRIDGE = {'rate_hz': 'rate', 'channel': 'bus', 'realtime': 'rt'}


def given(tmp_path, text: str, *ros: str):
    """check_all_given_names as rig_node runs it: bridge and controller in one process."""
    f = tmp_path / 'p.yaml'
    f.write_text(text)
    got = []
    nodes_main(
        'rig_node',
        'doc',
        [('can_bridge', BRIDGE), ('fdtsmc_controller', CONTROLLER)],
        lambda a: got.append(check_all_given_names(a)) or 0,
        ['rig_node', '--ros-args', '--params-file', str(f), *ros],
    )
    return got[0]


BOTH = (
    'can_bridge:\n  ros__parameters:\n    channel: can0\n'
    'fdtsmc_controller:\n  ros__parameters:\n    u_max: 8.0\n'
)


def test_a_p_name_need_only_be_one_nodes_and_each_node_gets_its_section(tmp_path) -> None:
    bridge, controller = given(tmp_path, BOTH, '-p', 'u_max:=9.0', '-p', 'channel:=can1')
    assert bridge.values['channel'] == 'can1' and controller.values['u_max'] == 9.0
    assert 'u_max' not in bridge.values or bridge.source('u_max') == '-p'


def test_a_section_name_the_node_lacks_is_refused_naming_the_node(tmp_path) -> None:
    text = BOTH.replace('    channel: can0\n', '    channel: can0\n    u_max: 8.0\n')
    with pytest.raises(StartupError) as e:
        given(tmp_path, text)  # u_max in the bridge's section: the controller's, not its
    assert 'can_bridge' in str(e.value) and 'u_max' in str(e.value)


def test_a_p_name_no_node_has_is_refused(tmp_path) -> None:
    with pytest.raises(StartupError) as e:
        given(tmp_path, BOTH, '-p', 'u_maxx:=9.0')
    assert "'u_max'" in str(e.value)  # the nearest name, from either node's table
    assert 'can_bridge, fdtsmc_controller' in str(e.value)


def test_a_file_without_a_section_for_one_of_the_nodes_is_refused(tmp_path) -> None:
    only_controller = 'fdtsmc_controller:\n  ros__parameters:\n    u_max: 8.0\n'
    with pytest.raises(StartupError) as e:
        given(tmp_path, only_controller)
    assert 'can_bridge' in str(e.value) and str(tmp_path / 'p.yaml') in str(e.value)


def refused_process_wide(tmp_path, text: str, *ros: str) -> str | None:
    """rig_node's check of PER_NODE_ONLY names: the refusal's text, or None if accepted."""
    from fdtsmc_ros.nodes.rig_node import refuse_process_wide

    f = tmp_path / 'p.yaml'
    f.write_text(text)
    try:
        nodes_main(
            'rig_node',
            'doc',
            [('can_bridge', BRIDGE), ('fdtsmc_controller', CONTROLLER)],
            lambda a: refuse_process_wide(a) or 0,
            ['rig_node', '--ros-args', '--params-file', str(f), *ros],
        )
    except StartupError as exc:
        return str(exc)
    return None


RATES = (
    'can_bridge:\n  ros__parameters:\n    rate_hz: 500.0\n'
    'fdtsmc_controller:\n  ros__parameters:\n    rate_hz: 200.0\n'
)


def test_rate_hz_for_the_whole_process_is_refused_naming_both_sections(tmp_path) -> None:
    # the bridge's poll rate and the law's rate: a -p would set both to one value
    said = refused_process_wide(tmp_path, RATES, '-p', 'rate_hz:=300.0')
    assert said is not None and 'rate_hz given by -p' in said
    assert 'can_bridge' in said and 'fdtsmc_controller' in said
    wildcard = '/**:\n  ros__parameters:\n    rate_hz: 300.0\n' + BOTH
    said = refused_process_wide(tmp_path, wildcard)
    assert said is not None and 'rate_hz given by a /** section' in said


def test_rate_hz_from_each_nodes_section_and_other_p_names_are_accepted(tmp_path) -> None:
    assert refused_process_wide(tmp_path, RATES) is None
    assert refused_process_wide(tmp_path, RATES, '-p', 'u_max:=9.0') is None
    # a wildcard rate the bridge's own section overrides reaches the controller alone
    one = '/**:\n  ros__parameters:\n    rate_hz: 200.0\n' + RATES.split('fdtsmc_controller')[0]
    one += 'fdtsmc_controller:\n  ros__parameters:\n    u_max: 8.0\n'
    assert refused_process_wide(tmp_path, one) is None


def test_the_composed_loop_says_whose_scheduling_it_runs_at() -> None:
    from fdtsmc_ros.nodes.rig_node import realtime_note

    # the controller asks, the bridge does not, the process is not real-time: a warning
    warn, line = realtime_note(True, False, False, 'realtime off')
    assert warn and 'do not apply' in line and 'can_bridge section' in line
    # the bridge's realtime runs the loop: its own line, no warning
    granted = 'realtime: SCHED_FIFO priority 10; memory locked; CPUs 1'
    assert realtime_note(True, True, True, granted) == (
        False,
        f"composed: the tick runs in the bridge's bus thread ({granted})",
    )
    # started real-time by its parent (fdtsmc hil's fifo): said, not warned
    warn, line = realtime_note(True, False, True, 'realtime off')
    assert not warn and 'the process was started with' in line
    # nobody asked: normal priority, said
    warn, line = realtime_note(False, False, False, 'realtime off')
    assert not warn and 'normal priority' in line
