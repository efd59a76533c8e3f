"""The cases ``fdtsmc demo`` runs, each a params file for its three nodes and a goal.

- ``rig`` (the default): the shipped rig defaults, config/rig.yaml's controller section as
  it ships, on the sim plant of a rig case of the family (``model.family``: realistic_rig()
  by default, worst_corner() on request): its masses, friction, actuator delay and lag and
  encoder zeros, the pole starting where the case says (inside the 0.1 rad engage window),
  no disturbance. The law keeps its nominal model: the difference is the model error a
  real rig has. Goal: tight over the last seconds (``sim.metrics.RIG_GOAL``).
- ``paper``: config/cartpole_sim.yaml as printed (FDTSMC12, first differences, 500 Hz,
  x0 = [-pi/6, 0, 0, 0], seeded disturbances). Goal: the pole up (within 0.1 rad) over the
  last 5 s (at most the second half of the run).
- ``params``: a user's file, judged as the paper's case.

The rig case's params file is written next to the run's outputs, so what ran stays known.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fdtsmc_ros.model.encoder import TWO_PI
from fdtsmc_ros.model.names import (
    CONTROLLER_NODE,
    DIAGNOSTICS_TOPIC,
    EFFORT_TOPIC,
    GROUND_TRUTH_TOPIC,
    JOINT_STATES_TOPIC,
    STATUS_TOPIC,
)
from fdtsmc_ros.params import files
from fdtsmc_ros.params.resources import config_file

RIG_CASES = ('realistic', 'worst')
#: The emulated drive's limit as a force: Kt * current_limit / r_pulley (config/rig.yaml's
#: bridge: 8.27/270 N m/A, 10 A, 12.5 mm), what the sim's actuator can apply at most.
RIG_FORCE_LIMIT = 8.27 / 270.0 * 10.0 / 0.0125
#: The track's hard stops (the emulator's too); the controller lets go at 0.35 m.
RIG_TRACK_HALF_LENGTH = 0.4
#: The paper's case's goal: the pole within this of upright over the last PAPER_WINDOW_S
#: (at most the run's second half).
PAPER_POLE_RAD = 0.1
PAPER_WINDOW_S = 5.0
#: The recorder's topics, relative as the shipped files have them: the recorder resolves
#: them in its own namespace ('/joint_states' in the root, '/r1/joint_states' under /r1).
RECORDED = [JOINT_STATES_TOPIC, EFFORT_TOPIC, STATUS_TOPIC, DIAGNOSTICS_TOPIC, GROUND_TRUTH_TOPIC]


@dataclass(frozen=True)
class DemoCase:
    """One demo run: the params file it uses, its title and the goal it is judged by."""

    name: str  # rig, paper or params
    title: str  # one line naming what runs, for the summary
    params: Path
    goal: str  # 'tight' (core.metrics.RIG_GOAL) or 'upright' (the paper's)
    pole_cpr: int = 500


def paper_case() -> DemoCase:
    return DemoCase(
        'paper',
        'paper: the printed FDTSMC12 case of Section 4.1 '
        '(config/cartpole_sim.yaml: first differences at 500 Hz, x0 = -pi/6, '
        'disturbances)',
        config_file('cartpole_sim'),
        'upright',
    )


def params_case(path: Path) -> DemoCase:
    return DemoCase('params', f'params: {path}', path, 'upright')


def _case(which: str):
    from fdtsmc_ros.model import family

    if which == 'realistic':
        return family.realistic_rig()
    if which == 'worst':
        return family.worst_corner()
    raise ValueError(f'unknown rig case {which!r}; known: {", ".join(RIG_CASES)}')


def sim_parameters(case: Any, controller: dict[str, Any]) -> dict[str, Any]:
    """cartpole_sim's parameters for a ``model.family.RigCase``, sensed as ``controller`` expects.

    The controller's encoder resolution and pulley are the sim's.
    sim_config puts count 0 at ``zero_offset`` counts above the true zero (count =
    floor(v / step - offset)), the family at zero phase f (count = floor(v / step + f)):
    offset = -f.
    """
    p = case.plant
    return {
        'system': 'cartpole',
        'm_c': float(p.m_c),
        'm_p': float(p.m_p),
        'L': float(p.L),
        'g': float(p.g),
        'cart_coulomb': float(p.cart_coulomb),
        'cart_viscous': float(p.cart_viscous),
        'pole_damping': float(p.pole_damping),
        'actuation_delay': float(case.delay),
        'actuation_lag': float(case.lag),
        'x0': [float(v) for v in case.x0],
        'physics_rate_hz': 1000.0,
        'publish_rate_hz': 1000.0,
        'quantize': True,
        'pole_cpr': int(controller.get('pole_cpr', 500)),
        'cart_cpr': int(controller.get('cart_cpr', 500)),
        'pulley_radius': float(controller.get('pulley_radius', 0.0125)),
        'centred': False,
        'pole_zero_offset': float(case.pole_zero_offset),
        'cart_zero_offset': float(case.cart_zero_offset),
        'disturbance_bound': 0.0,
        'track_limit': RIG_TRACK_HALF_LENGTH,
        'force_limit': RIG_FORCE_LIMIT,
        'hold_until_command': True,
    }


def rig_params(which: str = 'realistic', rig_yaml: Path | None = None) -> dict[str, Any]:
    """The three nodes' sections: the sim on the case, the controller as rig.yaml ships.

    Keyed ``/**/NODE`` (params.files.document; reach a block with params.files.block), so
    the demo's file also runs under a namespace.
    """
    controller = files.section(rig_yaml or config_file('rig'), CONTROLLER_NODE)
    return files.document(
        {
            'cartpole_sim': sim_parameters(_case(which), controller),
            CONTROLLER_NODE: controller,
            'mcap_recorder': {'topics': RECORDED},
        }
    )


def describe_controller(controller: dict[str, Any]) -> str:
    est = controller.get('estimator', 'first_difference')
    if est == 'lowpass':
        est += f' (tau {controller.get("velocity_tau", 0.02):g} s)'
    return (
        f'{controller.get("law", "FDTSMC12")} at {controller.get("rate_hz", 500.0):g} Hz, '
        f'{est}, u_max {controller.get("u_max", 40.0):g} N'
    )


def rig_case(which: str, out: Path) -> DemoCase:
    """Write the rig case's params file into ``out`` and name it."""
    import yaml

    params = rig_params(which)
    path = out / f'demo_rig_{which}.yaml'
    header = (
        f"# fdtsmc demo, rig case: config/rig.yaml's controller on the {which} sim "
        'plant (core.family).\n'
    )
    path.write_text(header + yaml.safe_dump(params, sort_keys=False), encoding='utf-8')
    case = _case(which)
    controller = files.block(params, CONTROLLER_NODE)
    title = (
        f'rig: the shipped rig defaults (config/rig.yaml: '
        f'{describe_controller(controller)}) on the {case.describe()}'
    )
    return DemoCase('rig', title, path, 'tight', int(controller.get('pole_cpr', 500)))


def pole_step(case: DemoCase) -> float:
    """One pole encoder count, rad."""
    return TWO_PI / case.pole_cpr
