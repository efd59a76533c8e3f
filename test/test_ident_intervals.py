"""``fdtsmc identify`` writes a 95 % interval beside every fitted value (issue 22).

The issue asks for "a 95 % interval for every fitted value, printed and written beside the
values in the params YAML as comments or a side file". One identification of a rehearsed
25 s excitation bag (the realistic rig), then:

- the side file ``OUT.intervals.yaml`` holds every parameter the fit estimates (ident.model
  PARAMS), each interval finite, +-2 SE around its value as the file's assumptions say, and
  containing the value;
- every fitted value the params file writes (controller and sim sections) carries its
  interval as a comment, that interval is the side file's (the controller's Coulomb scaled
  as its value is) and it brackets the value written on the same line;
- the interval plot ``OUT.intervals.png`` is a PNG of its own, beside the trajectory plot.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import re

import pytest
import yaml

from fdtsmc_ros.cli import identify
from fdtsmc_ros.ident.excitation import ExcitationDesign
from fdtsmc_ros.ident.model import PARAMS
from fdtsmc_ros.ident.rehearse import rehearse, write_bag
from fdtsmc_ros.model.family import realistic_rig

pytestmark = pytest.mark.pure

CONTROLLER = '/**/fdtsmc_controller'
SIM = '/**/cartpole_sim'
COULOMB_FRACTION = 0.9  # the controller's friction_coulomb: 90 % of the identified (report.py)
# params-file key -> (fit parameter, scale of the written value): what identify writes.
CONTROLLER_KEYS = {
    'm_c': ('m_c', 1.0),
    'm_p': ('m_p', 1.0),
    'L': ('L', 1.0),
    'friction_coulomb': ('cart_coulomb', COULOMB_FRACTION),
    'friction_viscous': ('cart_viscous', 1.0),
    'swing_up_friction_coulomb': ('cart_coulomb', 1.0),
    'swing_up_friction_viscous': ('cart_viscous', 1.0),
}
SIM_KEYS = {
    'm_c': 'm_c',
    'm_p': 'm_p',
    'L': 'L',
    'cart_coulomb': 'cart_coulomb',
    'cart_viscous': 'cart_viscous',
    'pole_damping': 'pole_damping',
    'actuation_delay': 'delay',
}
COMMENT = re.compile(r'^    (\w+): (\S+)  # 95 % \[(\S+), (\S+)\]')
ROOT = Path(__file__).resolve().parent.parent
PNG = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def identified(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp('ident_intervals')
    rec = rehearse(realistic_rig(), ExcitationDesign(duration=25.0), command_jitter=0.0005)
    write_bag(rec, d / 'bag')
    out = d / 'ident.yaml'
    p = argparse.ArgumentParser()
    identify.add_arguments(p)
    args = p.parse_args(
        [str(d / 'bag'), '--out', str(out), '--params', str(ROOT / 'config' / 'rig.yaml')]
    )
    assert identify.run(args) == 0
    return {'dir': d, 'out': out, 'side': d / 'ident.intervals.yaml'}


def _side(identified: dict) -> dict:
    return yaml.safe_load(identified['side'].read_text())['intervals']


def _commented(text: str) -> dict[str, dict[str, tuple[float, float, float]]]:
    """{section: {key: (value, lower, upper)}} from the params file's interval comments."""
    out: dict[str, dict[str, tuple[float, float, float]]] = {}
    section = None
    for line in text.splitlines():
        if line and not line.startswith((' ', '#')):
            section = line.rstrip(':').strip('\'"')
        m = COMMENT.match(line)
        if m and section is not None:
            key, value, lo, hi = m.groups()
            out.setdefault(section, {})[key] = (float(value), float(lo), float(hi))
    return out


def test_side_file_has_every_fitted_parameter_and_its_interval_brackets_it(identified) -> None:
    rows = _side(identified)
    assert set(rows) == set(PARAMS)
    for k, row in rows.items():
        lo, hi = row['ci95']
        value, se = row['value'], row['se']
        assert all(math.isfinite(x) for x in (lo, hi, value, se)), k
        if row['status'] == 'held at nominal':
            assert lo == value == hi, k
            continue
        assert se > 0 and lo < value < hi, (k, row)
        # +-2 SE, as the assumptions line states
        assert value - lo == pytest.approx(2 * se, rel=1e-9), k
        assert hi - value == pytest.approx(2 * se, rel=1e-9), k
    assert '+-2 SE' in yaml.safe_load(identified['side'].read_text())['assumptions']


def test_params_file_writes_each_interval_beside_its_value(identified) -> None:
    text = identified['out'].read_text()
    data = yaml.safe_load(text)
    commented = _commented(text)
    rows = _side(identified)
    for section, keys in (
        (CONTROLLER, CONTROLLER_KEYS),
        (SIM, {k: (v, 1.0) for k, v in SIM_KEYS.items()}),
    ):
        written = data[section]['ros__parameters']
        for key, (param, scale) in keys.items():
            row = rows[param]
            if row['status'] == 'held at nominal':
                continue
            assert key in commented.get(section, {}), f'{section} {key}: no interval comment'
            value, lo, hi = commented[section][key]
            assert value == pytest.approx(written[key], rel=1e-12)  # the line's own value
            assert lo <= written[key] <= hi, (section, key, lo, written[key], hi)
            # the side file's interval (5 significant digits in the comment) and value
            assert lo == pytest.approx(scale * row['ci95'][0], rel=1e-4), (section, key)
            assert hi == pytest.approx(scale * row['ci95'][1], rel=1e-4), (section, key)
            # written rounded (6 decimals; the balance friction 4 significant digits)
            assert written[key] == pytest.approx(scale * row['value'], rel=1e-3, abs=1e-6), key


def test_interval_plot_is_written_beside_the_trajectory_plot(identified) -> None:
    d = identified['dir']
    intervals, trajectories = d / 'ident.intervals.png', d / 'ident.png'
    data = intervals.read_bytes()
    assert data[:8] == PNG and len(data) > 10_000
    assert trajectories.read_bytes()[:8] == PNG
    assert data != trajectories.read_bytes()
