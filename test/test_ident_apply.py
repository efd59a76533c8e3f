"""``fdtsmc identify --apply``: only the plant and friction change, every other line stays.

The in-place editor on its own (text kept byte for byte, a missing key added to its block,
a missing node appended, a file it cannot edit refused), and what apply writes from a fit:
held values kept, the rest written with their intervals.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from fdtsmc_ros.ident.report import applied_values, edit_params_text

pytestmark = pytest.mark.pure

BASE = """# a rig file, with comments
fdtsmc_controller:
  ros__parameters:
    system: cartpole
    law: LQR
    m_c: 0.411   # the old cart
    m_p: 0.078
    lqr_q: [100.0, 1.0, 300.0, 1.0]
    friction_coulomb: 1.0

# the bridge
can_bridge:
  ros__parameters:
    channel: can0
"""


def test_edit_keeps_every_other_line():
    values = {
        ('fdtsmc_controller', 'm_c'): (0.4705, '95 % [0.47, 0.471]'),
        ('fdtsmc_controller', 'friction_viscous'): (1.3, 'new'),
        ('cartpole_sim', 'm_c'): (0.4705, 'sim'),
        ('cartpole_sim', 'pole_damping'): (1e-05, 'tiny'),
    }
    new = edit_params_text(BASE, values)
    expect = (
        BASE.replace('    m_c: 0.411   # the old cart', '    m_c: 0.4705  # 95 % [0.47, 0.471]')
        .replace(
            '    friction_coulomb: 1.0\n',
            '    friction_coulomb: 1.0\n    friction_viscous: 1.3  # new\n',
        )
        .rstrip('\n')
        + '\n\ncartpole_sim:\n  ros__parameters:\n    m_c: 0.4705  # sim\n'
        '    pole_damping: 1.0e-05  # tiny\n'
    )
    assert new == expect
    data = yaml.safe_load(new)
    assert data['cartpole_sim']['ros__parameters']['pole_damping'] == 1e-05  # a float
    assert data['fdtsmc_controller']['ros__parameters']['lqr_q'] == [100.0, 1.0, 300.0, 1.0]


def test_a_file_it_cannot_edit_in_place_is_refused():
    flow = 'fdtsmc_controller: {ros__parameters: {m_c: 0.4}}\n'
    with pytest.raises(ValueError, match='ros__parameters'):
        edit_params_text(flow, {('fdtsmc_controller', 'm_c'): (0.5, '')})
    twice = BASE.replace('    m_p: 0.078\n', '    m_p: 0.078\n    m_c: 0.5\n')
    with pytest.raises(ValueError, match='more than once'):
        edit_params_text(twice, {('fdtsmc_controller', 'm_c'): (0.5, '')})


def test_the_shipped_rig_file_round_trips():
    text = Path('config/rig.yaml').read_text()
    values = {('fdtsmc_controller', 'm_c'): (0.5, 'x'), ('cartpole_sim', 'm_p'): (0.07, 'y')}
    new_text = edit_params_text(text, values)
    new = yaml.safe_load(new_text)
    base = yaml.safe_load(text)
    # the shipped keys (/**/NODE, any namespace) kept; the missing sim block added in them
    assert new['/**/fdtsmc_controller']['ros__parameters'].pop('m_c') == 0.5
    base['/**/fdtsmc_controller']['ros__parameters'].pop('m_c')
    assert new.pop('/**/cartpole_sim') == {'ros__parameters': {'m_p': 0.07}}
    assert new == base
    kept = [ln for ln in text.splitlines() if not ln.startswith('    m_c:')]
    assert [ln for ln in new_text.splitlines() if not ln.startswith('    m_c:')][
        : len(kept)
    ] == kept


def test_a_plain_file_stays_plain_and_a_wildcard_one_wildcard():
    """The edit adds a missing node's block in the file's own key style."""
    values = {('cartpole_sim', 'm_p'): (0.07, 'y')}
    assert edit_params_text(BASE, values).endswith(
        '\ncartpole_sim:\n  ros__parameters:\n    m_p: 0.07  # y\n'
    )
    wild = BASE.replace('fdtsmc_controller:', '/**/fdtsmc_controller:').replace(
        'can_bridge:', '/**/can_bridge:'
    )
    values[('fdtsmc_controller', 'm_c')] = (0.5, 'x')
    new = edit_params_text(wild, values)
    assert '    m_c: 0.5  # x' in new and new.endswith(
        '\n/**/cartpole_sim:\n  ros__parameters:\n    m_p: 0.07  # y\n'
    )
    assert yaml.safe_load(new)['/**/fdtsmc_controller']['ros__parameters']['m_c'] == 0.5


def test_the_identified_file_keeps_the_base_keys_and_writes_wildcards_from_nothing():
    """``fdtsmc identify --out``: the base's /**/ blocks (with interval comments), else /**/."""
    from fdtsmc_ros.ident.report import params_yaml

    base = yaml.safe_load(Path('config/rig.yaml').read_text())
    text, _ = params_yaml(_Res(), base)
    data = yaml.safe_load(text)
    assert list(data) == [*base, '/**/cartpole_sim']
    assert data['/**/fdtsmc_controller']['ros__parameters']['m_c'] == 0.47
    assert any(ln.startswith('    m_c: 0.47  # 95 %') for ln in text.splitlines())
    text, _ = params_yaml(_Res(), None)
    assert list(yaml.safe_load(text)) == ['/**/fdtsmc_controller', '/**/cartpole_sim']
    plain, _ = params_yaml(_Res(), {'fdtsmc_controller': {'ros__parameters': {'law': 'LQR'}}})
    assert list(yaml.safe_load(plain)) == ['fdtsmc_controller', 'cartpole_sim']


# The fitted plant: the sim section takes it as it is (under its own names for the delay).
FIT_PLANT = {
    'm_c': 0.47,
    'm_p': 0.069,
    'L': 0.192,
    'cart_coulomb': 0.62,
    'cart_viscous': 1.35,
    'pole_damping': 0.0011,
}


class _Res:
    """Just what applied_values reads from a FitResult."""

    def __init__(self, held=(), wide=()):
        self.values = {**FIT_PLANT, 'delay': 0.0037, 'pole_offset': 0.0}
        self.se = {k: 0.01 * abs(v) for k, v in self.values.items()}
        self.held = held
        self.identified = {k: k not in held and k not in wide for k in self.values}

    def interval(self, k):
        return self.values[k] - 2 * self.se[k], self.values[k] + 2 * self.se[k]


def test_apply_writes_the_plant_and_friction_and_keeps_what_was_held():
    values, kept = applied_values(_Res())
    ctl = {k: v for (n, k), (v, _) in values.items() if n == 'fdtsmc_controller'}
    sim = {k: v for (n, k), (v, _) in values.items() if n == 'cartpole_sim'}
    assert ctl == {
        'm_c': 0.47,
        'm_p': 0.069,
        'L': 0.192,
        'friction_coulomb': round(0.9 * 0.62, 4),
        'friction_viscous': 1.35,
        'swing_up_friction_coulomb': 0.62,
        'swing_up_friction_viscous': 1.35,
    }
    assert sim == {**FIT_PLANT, 'actuation_delay': 0.0037, 'actuation_lag': 0.0}
    assert kept == []
    values, kept = applied_values(_Res(held=('m_p', 'L', 'pole_damping'), wide=('cart_viscous',)))
    names = {k for _, k in values}
    assert not names & {'m_p', 'L', 'pole_damping'}
    assert ('fdtsmc_controller', 'friction_viscous') in values  # written, with a warning
    assert 'WIDER THAN GOAL' in values[('fdtsmc_controller', 'friction_viscous')][1]
    assert sum('held at nominal' in k for k in kept) == 5
    assert any('friction_viscous written as estimated' in k for k in kept)


@pytest.mark.parametrize(('was', 'written'), [(1.0, 0.6), (0.146, 0.146), (None, 0.6)])
def test_the_identified_file_never_trusts_the_model_less_than_the_base_did(was, written):
    """``--out``: observer_force 0.6 for an identified model, unless the base trusted it more.

    A set tuned with a smaller force (config/rig_fdtsmc12.yaml) keeps its own: its gains were
    tuned on that observer, and the identified model misses no more force than the nominal.
    """
    from fdtsmc_ros.ident.report import params_yaml

    ctl = {'system': 'cartpole', 'law': 'LQR', 'estimator': 'observer'}
    if was is not None:
        ctl['observer_force'] = was
    text, notes = params_yaml(_Res(), {'fdtsmc_controller': {'ros__parameters': ctl}})
    got = yaml.safe_load(text)['fdtsmc_controller']['ros__parameters']['observer_force']
    assert got == written
    assert any('observer_force' in n for n in notes) == (written != was)
