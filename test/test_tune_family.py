"""`fdtsmc tune` end to end on a tiny family: local pool, resume, and a Dask LocalCluster."""

from __future__ import annotations

import json

import pytest
import yaml

from fdtsmc_ros.cli import main as cli
from fdtsmc_ros.control.config import controller_config
from fdtsmc_ros.params.resources import config_file
from fdtsmc_ros.studies import tune_family

pytestmark = pytest.mark.slow

TINY = [
    '--params',
    str(config_file('rig')),
    '--law',
    'FDTSMC13',
    '--plants',
    '2',
    '--duration',
    '3',
    '--pop',
    '4',
    '--check-plants',
    '2',
    '--seed',
    '3',
]


def _params(out):
    # the base file's keys kept (config/rig*.yaml: /**/NODE)
    return yaml.safe_load((out / 'params.yaml').read_text())['/**/fdtsmc_controller'][
        'ros__parameters'
    ]


@pytest.fixture(scope='module')
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('tune') / 'local'
    assert cli.main(['tune', *TINY, '--gens', '2', '--workers', '2', '--out', str(out)]) == 0
    return out


def test_writes_loadable_params_report_and_figure(local_run):
    p = _params(local_run)
    cfg = controller_config(p)  # the nodes load it the same way
    assert cfg.law_name == 'FDTSMC13'
    report = (local_run / 'report.md').read_text()
    assert '| tuned FDTSMC13 |' in report and '| LQR, same sensing |' in report
    assert (local_run / 'distribution.png').stat().st_size > 5_000
    result = json.loads((local_run / 'result.json').read_text())
    assert result['check']['tuned']['plants'] == 2
    assert json.loads((local_run / 'state.json').read_text())['gen'] == 2


def test_resume_gives_the_same_answer(local_run, tmp_path):
    out = tmp_path / 'resumed'
    assert cli.main(['tune', *TINY, '--gens', '1', '--workers', '1', '--out', str(out)]) == 0
    assert json.loads((out / 'state.json').read_text())['gen'] == 1
    assert cli.main(['tune', *TINY, '--gens', '2', '--workers', '1', '--out', str(out)]) == 0
    assert json.loads((out / 'state.json').read_text())['gen'] == 2
    assert _params(out) == _params(local_run)


def test_dask_local_cluster_gives_the_same_answer(local_run, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
    ) as cluster:
        out = tmp_path / 'dask'
        assert (
            cli.main(
                [
                    'tune',
                    *TINY,
                    '--gens',
                    '2',
                    '--dask',
                    cluster.scheduler_address,
                    '--out',
                    str(out),
                ]
            )
            == 0
        )
    assert _params(out) == _params(local_run)


def test_another_search_in_the_same_out_is_refused(local_run, capsys):
    args = ['tune', *TINY, '--gens', '2', '--workers', '1', '--out', str(local_run)]
    args[args.index('--seed') + 1] = '4'
    assert cli.main(args) == 2
    assert 'another search' in capsys.readouterr().err


def test_bad_params_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('fdtsmc_controller:\n  ros__parameters:\n    rate_hz: -5.0\n')
    args = ['tune', *TINY, '--gens', '1', '--workers', '1', '--out', str(tmp_path / 'o')]
    args[args.index('--params') + 1] = str(bad)
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('fdtsmc tune: rate_hz must be')


def test_cost_ranks_falls_by_when():
    import numpy as np

    res = {
        'pole_counts': np.array([[1.0, 500.0], [1.0, 500.0]]),
        'cart_m': np.array([[0.01, 1.0], [0.01, 1.0]]),
        'tv_per_s': np.array([[10.0, 0.0], [10.0, 0.0]]),
        'survived': np.array([[True, False], [True, False]]),
        'fell_at': np.array([[np.inf, 5.0], [np.inf, 50.0]]),
    }
    c = tune_family.cost(res, 60.0)
    assert c[1] < c[0]


def test_contain_start_never_opens_a_zero_floor() -> None:
    """A start near a linear box's floor of 0 keeps the floor (cart_integral >= 0).

    A start of 0.1 must not widen the box to values the parameter's rule refuses.
    """
    from fdtsmc_ros.control.config import controller_config
    from fdtsmc_ros.params.resources import config_file
    from fdtsmc_ros.studies.tune_family import Space, read_params

    base = {**read_params(config_file('rig_fdtsmc12')), 'cart_integral': 0.1}
    space = Space(base, 'FDTSMC12').contain_start(keep_floor=('gamma1', 'gamma2', 'gamma3'))
    i = space.names.index('cart_integral')
    assert space.lo[i] == 0.0
    lows = space.params(space.lo)  # the box's every lower corner is a valid set
    assert controller_config(lows).cart_integral == 0.0


def test_a_parameter_error_survives_a_worker_process() -> None:
    """Raised in a pool's worker, it reaches the caller as itself (it used to break the pool)."""
    import pickle

    from fdtsmc_ros.params.rules import ParameterError

    e = pickle.loads(pickle.dumps(ParameterError('cart_integral', '>= 0', -0.04)))
    assert isinstance(e, ParameterError)
    assert (e.name, e.rule, e.value) == ('cart_integral', '>= 0', -0.04)
    assert str(e) == 'cart_integral must be >= 0 (got -0.04)'
