"""The controller's flat parameter set (what ``ros2 param`` sees) and its validated configuration.

One table declares every parameter: the node declares from it, ``--help`` prints it, and
``controller_config`` turns a flat dict of values into checked core objects, raising
ParameterError on the first broken rule. The node calls it for the params file at start
and for every live change, so both are refused the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, cast

from fdtsmc_ros.control.estimators import ESTIMATORS, VelocityEstimator
from fdtsmc_ros.control.gains import LAWS, SYSTEMS, Gains, validate
from fdtsmc_ros.control.laws import Law, make_law
from fdtsmc_ros.control.supervisor import SafetyConfig
from fdtsmc_ros.control.swing_up_params import SWING_UP_PARAMS, SwingUpConfig, swing_up_config
from fdtsmc_ros.model.encoder import Encoder
from fdtsmc_ros.model.plants import CartPole, Plant, Tora
from fdtsmc_ros.params.rules import NON_NEGATIVE, POSITIVE, ParameterError
from fdtsmc_ros.params.table import Param

if TYPE_CHECKING:
    from fdtsmc_ros.control.observer import StateObserver

_G = Gains()
TIMERS = ('deadline', 'rclpy', 'sample')
#: What the observer is fed (``observer_input``): the force the drive reports as applied, or the
#: force act() commanded (bags recorded before joint states carried the applied effort).
OBSERVER_INPUTS = ('applied', 'commanded')
_GAIN_TEXT = {
    'lambda1': 'sigma1 coefficient lambda1 (> 0)',
    'lambda2': 'sigma1 coefficient lambda2 (> 0; TORA FDTSMC12: linear term, not printed)',
    'lambda3': 'sigma2 coefficient lambda3 (> 0)',
    'lambda4': 'sigma2 coefficient lambda4 (> 0)',
    'gamma1': 'exponent gamma1 (> 1; in (1, 2] where the surface is s3)',
    'gamma2': 'exponent gamma2 (in (1, 2], erratum 1 of eq. 22)',
    'gamma3': 'exponent gamma3 (> 1; in (1, 2] for FDTSMC13/NDTSMC on the cart-pole)',
    'gamma4': 'exponent gamma4 (TORA, in (1, 2])',
    'k1': 'linear reaching gain k1 (> 0; >= 0 for DSMC)',
    'k2': 'power reaching gain k2 (> 0; >= 0 for DSMC)',
    'K': 'switching gain K of K sat(sigma b / phi1) (> 0)',
    'rho': 'reaching exponent rho (0 < rho < 1)',
    'phi1': 'boundary layer phi1 of the switching term (> 0)',
    'phi_z': 'boundary layer phi_z of z = z_max sat(sigma / phi_z) (> 0)',
    'z_max': 'bound on the intermediate variable z (paper: 1; DSMC: < 1)',
    'u_max': 'effort saturation, N (cart-pole) or normalised torque (TORA)',
    'use_zdot': "keep z' in the equivalent control (backward difference); the paper drops it",
    'lqr_q': 'LQR state weights [q1, q2, q3, q4] (>= 0)',
    'lqr_r': 'LQR effort weight (> 0)',
}

CONTROLLER_PARAMS: tuple[Param, ...] = (
    Param('system', 'cartpole', 'plant model: cartpole or tora'),
    Param('law', 'FDTSMC12', 'control law: ' + ', '.join(LAWS)),
    *(
        Param(
            f.name,
            tuple(getattr(_G, f.name)) if f.name == 'lqr_q' else getattr(_G, f.name),
            _GAIN_TEXT[f.name],
        )
        for f in fields(Gains)
    ),
    Param('rate_hz', 500.0, 'control rate, Hz', 1.0, 5000.0),
    Param('estimator', 'first_difference', 'velocity estimator: ' + ', '.join(ESTIMATORS)),
    Param('velocity_tau', 0.02, 'low-pass time constant of the lowpass estimator, s', 0.0, 1.0),
    Param(
        'observer_force',
        2.0,
        'observer estimator: rms force the nominal model misses '
        '(friction, model error, delay), N; sets its Kalman gain',
        0.001,
        1000.0,
    ),
    Param(
        'observer_disturbance',
        0.0,
        'observer estimator: also estimate a force on the '
        'cart the model lacks (random walk of this rms rate, N/s) and cancel it (0: off)',
        0.0,
        10000.0,
    ),
    Param(
        'friction_coulomb',
        0.0,
        'Coulomb friction compensation added to the effort, '
        'N (x tanh(cart rate / friction_velocity); 0: none)',
        0.0,
        20.0,
    ),
    Param('friction_viscous', 0.0, 'viscous friction compensation, N s/m (0: none)', 0.0, 50.0),
    Param(
        'friction_velocity',
        0.02,
        'cart rate at which Coulomb compensation reaches 76 % (tanh width), m/s',
        0.0001,
        1.0,
    ),
    Param(
        'friction_adapt',
        0.0,
        'adapt the Coulomb compensation on line from the observer (rate, 1/s while the cart '
        'moves; friction_coulomb is the start; needs estimator observer; 0: fixed)',
        0.0,
        100.0,
    ),
    Param(
        'friction_adapt_max',
        3.0,
        'upper bound of the adapted Coulomb compensation, N (its lower bound is 0)',
        0.0,
        20.0,
    ),
    Param(
        'observer_input',
        'commanded',
        'force the observer is fed: commanded (what act() returned) or applied (the joint '
        "state's reported cart effort, 0 while the drive is disarmed, so arming does not "
        'kick; commanded where a sample carries none)',
    ),
    Param(
        'cart_integral',
        0.0,
        'integral action on the cart: the law sees x3 + '
        'cart_integral * integral(x3 dt), 1/s (0: none)',
        0.0,
        100.0,
    ),
    Param('m_c', 1.0, 'cart mass used by the law, kg'),
    Param('m_p', 0.05, 'pole mass used by the law, kg'),
    Param('L', 0.5, 'pole half-length used by the law, m'),
    Param('g', 9.81, 'gravity, m/s^2'),
    Param('eps', 0.1, 'TORA coupling eps (0 < eps < 1)'),
    Param(
        'pole_cpr',
        500,
        'pole encoder counts per revolution (first difference in counts)',
        1,
        1 << 24,
    ),
    Param('cart_cpr', 500, 'cart encoder counts per revolution of the pulley', 1, 1 << 24),
    Param('pulley_radius', 0.0125, 'cart pulley radius, m'),
    Param('engage_angle', 0.6, 'engage when |pole angle| <= this, rad'),
    Param('disengage_angle', 1.2, 'disengage when |pole angle| > this, rad'),
    Param('track_limit', 5.0, 'zero effort when |cart position| > this, m'),
    Param('stale_periods', 10, 'zero effort when no joint state for this many periods', 1, 10000),
    Param(
        'spin_us',
        0,
        'busy-wait before each deadline, us (0: none; costs a core share, '
        'and callbacks wait while it spins)',
        0,
        5000,
    ),
    Param(
        'timer',
        'deadline',
        'what drives the loop: deadline (absolute deadlines, callbacks '
        'between ticks), rclpy (create_timer, for comparison) or sample (each tick clocked '
        'by a new joint state, the deadline as a timeout)',
    ),
    Param(
        'rt_priority',
        0,
        'SCHED_FIFO priority for the node (1-99; 0: normal scheduling); '
        'needs CAP_SYS_NICE, as on a rig',
        0,
        99,
    ),
    # Swing-up from hanging (docs/guides/swing_up.md): off by default.
    *SWING_UP_PARAMS,
)
PARAM_NAMES = tuple(p.name for p in CONTROLLER_PARAMS)
DEFAULTS = {p.name: p.default for p in CONTROLLER_PARAMS}
# Remedies for a real rig (docs/guides/tuning.md), checked against their Param range.
EXTRA_NAMES = (
    'observer_force',
    'observer_disturbance',
    'friction_coulomb',
    'friction_viscous',
    'friction_velocity',
    'cart_integral',
    'friction_adapt',
    'friction_adapt_max',
)
_BY_NAME = {p.name: p for p in CONTROLLER_PARAMS}


def _ranged(name: str, value: object) -> float:
    p = _BY_NAME[name]
    v = NON_NEGATIVE.check(name, value)
    if not (cast(float, p.low) <= v <= cast(float, p.high)):  # every EXTRA_NAMES entry has both
        raise ParameterError(name, f'in [{p.low:g}, {p.high:g}]', value)
    return v


@dataclass(frozen=True)
class ControllerConfig:
    """The controller's parameters once checked: what the node and a replay build the core from."""

    system: str
    law_name: str
    plant: Plant
    gains: Gains
    rate_hz: float
    estimator: str
    velocity_tau: float
    observer_force: float
    observer_disturbance: float
    friction_coulomb: float
    friction_viscous: float
    friction_velocity: float
    cart_integral: float
    pole_encoder: Encoder
    cart_encoder: Encoder
    safety: SafetyConfig
    spin_s: float
    timer: str
    rt_priority: int
    swing_up: SwingUpConfig = field(default_factory=SwingUpConfig)
    observer_input: str = 'commanded'
    friction_adapt: float = 0.0
    friction_adapt_max: float = 3.0

    def make_law(self) -> Law:
        return make_law(self.plant, self.law_name, self.gains)

    def make_estimators(self) -> tuple[VelocityEstimator, VelocityEstimator]:
        """Rate estimators; with the observer, low-pass ones that seed it and carry over."""
        kind = 'lowpass' if self.estimator == 'observer' else self.estimator
        return (
            VelocityEstimator(kind, self.velocity_tau),
            VelocityEstimator(kind, self.velocity_tau),
        )

    def make_observer(self) -> StateObserver | None:
        """The state observer on the law's nominal plant (cart-pole only), else None."""
        if self.estimator != 'observer':
            return None
        from fdtsmc_ros.control.observer import StateObserver

        return StateObserver(
            self.observer_plant(),
            1.0 / self.rate_hz,
            self.pole_encoder.step,
            self.cart_encoder.step,
            self.observer_force,
            self.observer_disturbance,
        )

    def observer_plant(self) -> CartPole:
        """The law's model plus the friction the controller compensates (same belief)."""
        p = cast(CartPole, self.plant)  # the observer is the cart-pole's only
        return CartPole(
            m_c=p.m_c,
            m_p=p.m_p,
            L=p.L,
            g=p.g,
            cart_coulomb=self.friction_coulomb,
            cart_viscous=self.friction_viscous,
            coulomb_velocity=self.friction_velocity,
        )


def _choice(name: str, value: object, options: tuple[str, ...]) -> str:
    if value not in options:
        raise ParameterError(name, 'one of ' + ', '.join(options), value)
    return str(value)


def controller_config(values: dict[str, Any]) -> ControllerConfig:
    """Validate a full flat parameter dict; ParameterError names the first broken rule."""
    unknown = set(values) - set(PARAM_NAMES)
    if unknown:
        raise ParameterError(sorted(unknown)[0], 'a known parameter', values[sorted(unknown)[0]])
    v = dict(DEFAULTS)
    v.update(values)
    system = _choice('system', v['system'], SYSTEMS)
    law = _choice('law', v['law'], LAWS)
    plant: Plant
    if system == 'cartpole':
        plant = CartPole(m_c=v['m_c'], m_p=v['m_p'], L=v['L'], g=v['g'])
    else:
        plant = Tora(eps=v['eps'])
    gain_values = {f.name: v[f.name] for f in fields(Gains)}
    gain_values['lqr_q'] = tuple(gain_values['lqr_q'])
    gains = validate(system, law, Gains(**gain_values))
    rate = POSITIVE.check('rate_hz', v['rate_hz'])
    estimator = _choice('estimator', v['estimator'], ESTIMATORS)
    if estimator == 'observer' and system != 'cartpole':
        raise ParameterError('estimator', 'not observer for tora (cart-pole only)', estimator)
    VelocityEstimator('lowpass', v['velocity_tau'])
    extra = {name: _ranged(name, v[name]) for name in EXTRA_NAMES}
    if extra['friction_adapt'] > 0.0:
        # the estimate is driven by the observer's correction of the cart rate
        if estimator != 'observer':
            raise ParameterError(
                'friction_adapt', '0 unless estimator is observer', v['friction_adapt']
            )
        if extra['friction_coulomb'] > extra['friction_adapt_max']:
            raise ParameterError(
                'friction_coulomb',
                f'at most friction_adapt_max ({extra["friction_adapt_max"]:g} N): the '
                'adaptive estimate starts there',
                v['friction_coulomb'],
            )
    pole = Encoder(cpr=v['pole_cpr'])
    cart = Encoder(cpr=v['cart_cpr'], scale=POSITIVE.check('pulley_radius', v['pulley_radius']))
    stale_periods = v['stale_periods']
    if isinstance(stale_periods, bool) or not isinstance(stale_periods, int) or stale_periods < 1:
        raise ParameterError('stale_periods', 'an integer >= 1', stale_periods)
    safety = SafetyConfig(
        engage_angle=v['engage_angle'],
        disengage_angle=v['disengage_angle'],
        track_limit=v['track_limit'],
        stale_timeout=stale_periods / rate,
    )
    swing = swing_up_config(v, safety.track_limit)
    if swing.enabled and system != 'cartpole':
        raise ParameterError(
            'swing_up',
            'false for system tora (swing-up stands a hanging pole up: cart-pole only)',
            v['swing_up'],
        )
    if swing.enabled:
        safety = SafetyConfig(
            safety.engage_angle,
            safety.disengage_angle,
            safety.track_limit,
            safety.stale_timeout,
            swing_up=True,
        )
    spin = v['spin_us']
    if isinstance(spin, bool) or not isinstance(spin, int) or spin < 0:
        raise ParameterError('spin_us', 'an integer >= 0', spin)
    return ControllerConfig(
        system,
        law,
        plant,
        gains,
        rate,
        estimator,
        float(v['velocity_tau']),
        extra['observer_force'],
        extra['observer_disturbance'],
        extra['friction_coulomb'],
        extra['friction_viscous'],
        extra['friction_velocity'],
        extra['cart_integral'],
        pole,
        cart,
        safety,
        spin * 1e-6,
        _choice('timer', v['timer'], TIMERS),
        int(v['rt_priority']),
        swing,
        _choice('observer_input', v['observer_input'], OBSERVER_INPUTS),
        extra['friction_adapt'],
        extra['friction_adapt_max'],
    )


SIM_PARAMS: tuple[Param, ...] = (
    Param('system', 'cartpole', 'plant: cartpole or tora'),
    Param('m_c', 1.0, 'cart mass, kg'),
    Param('m_p', 0.05, 'pole mass, kg'),
    Param('L', 0.5, 'pole half-length, m'),
    Param('g', 9.81, 'gravity, m/s^2'),
    Param('eps', 0.1, 'TORA coupling (0 < eps < 1)'),
    Param('x0', (-0.5235987755982988, 0.0, 0.0, 0.0), 'initial state [x1, x2, x3, x4]'),
    Param('physics_rate_hz', 1000.0, 'RK4 step rate, Hz', 10.0, 20000.0),
    Param(
        'publish_rate_hz', 1000.0, 'joint state rate, Hz (divides the physics rate)', 1.0, 20000.0
    ),
    Param('quantize', True, 'publish positions as whole encoder counts'),
    Param('pole_cpr', 500, 'pole encoder counts per revolution', 1, 1 << 24),
    Param('cart_cpr', 500, 'cart encoder counts per pulley revolution', 1, 1 << 24),
    Param('pulley_radius', 0.0125, 'cart pulley radius, m'),
    Param('centred', False, 'encoder zero calibrated to the middle of a count'),
    Param('disturbance_bound', 0.0873, 'bound on d1, d2 (paper: 0.0873)', 0.0, 100.0),
    Param('disturbance_seed', 1, 'seed of the disturbance waveform', 0, 1 << 31),
    Param('command_timeout', 0.05, 'apply zero force when no command for this long, s'),
    Param('publish_ground_truth', True, 'also publish the true state on ~/ground_truth'),
    Param('track_limit', 10.0, 'hard stops of the cart, m (velocity zeroed there)'),
    Param('hold_until_command', True, 'hold x0 until the first effort command arrives'),
    Param(
        'wait_for_subscribers',
        0,
        'hold x0 and publish nothing until /joint_states has '
        'this many matched readers (the demo: controller and recorder)',
        0,
        100,
    ),
    # The rig's imperfections (read at start; 0 keeps the paper's ideal plant).
    Param('cart_coulomb', 0.0, 'cart Coulomb friction, N', 0.0, 100.0),
    Param('cart_viscous', 0.0, 'cart viscous friction, N s/m', 0.0, 1000.0),
    Param('pole_damping', 0.0, 'pole pivot viscous damping, N m s', 0.0, 10.0),
    Param('actuation_delay', 0.0, 'transport delay from command to force, s', 0.0, 1.0),
    Param('actuation_lag', 0.0, 'first-order lag of the force after the delay, s', 0.0, 1.0),
    Param(
        'pole_zero_offset',
        0.0,
        'where inside a count the pole encoder zero landed, [0, 1) '
        '(core.encoder zero_phase, as the rig family: 0 floor, 0.5 centred)',
        0.0,
        1.0,
    ),
    Param(
        'cart_zero_offset',
        0.0,
        'where inside a count the cart encoder zero landed, [0, 1)',
        0.0,
        1.0,
    ),
    Param(
        'force_limit',
        200.0,
        'largest force the actuator can apply, N (commands beyond it are clamped with a warning)',
        0.0,
        1e6,
    ),
)
SIM_DEFAULTS = {p.name: p.default for p in SIM_PARAMS}


@dataclass(frozen=True)
class SimConfig:
    """The simulator's parameters once checked: plant, start, rates, sensing and rig effects."""

    system: str
    plant: Plant
    x0: tuple[float, float, float, float]
    physics_rate_hz: float
    publish_every: int
    pole_encoder: Encoder | None
    cart_encoder: Encoder | None
    disturbance_bound: float
    disturbance_seed: int
    command_timeout: float
    publish_ground_truth: bool
    track_limit: float
    hold_until_command: bool
    wait_for_subscribers: int
    cart_coulomb: float = 0.0
    cart_viscous: float = 0.0
    pole_damping: float = 0.0
    actuation_delay: float = 0.0
    actuation_lag: float = 0.0
    force_limit: float = 200.0


def sim_config(values: dict[str, Any]) -> SimConfig:
    """Validate the simulator's flat parameters; ParameterError names the first broken rule."""
    v = dict(SIM_DEFAULTS)
    v.update(values)
    system = _choice('system', v['system'], SYSTEMS)
    plant: Plant = (
        CartPole(m_c=v['m_c'], m_p=v['m_p'], L=v['L'], g=v['g'])
        if system == 'cartpole'
        else Tora(eps=v['eps'])
    )
    x0 = tuple(float(a) for a in v['x0'])
    if len(x0) != 4 or not all(map(_finite, x0)):
        raise ParameterError('x0', 'four finite numbers', v['x0'])
    phys = POSITIVE.check('physics_rate_hz', v['physics_rate_hz'])
    pub = POSITIVE.check('publish_rate_hz', v['publish_rate_hz'])
    every = round(phys / pub)
    if every < 1 or abs(every * pub - phys) > 1e-6 * phys:
        raise ParameterError('publish_rate_hz', f'a divisor of physics_rate_hz ({phys:g})', pub)
    pole = cart = None
    if v['quantize']:
        for name in ('pole_zero_offset', 'cart_zero_offset'):
            if not (_finite(v[name]) and 0.0 <= v[name] < 1.0):
                raise ParameterError(name, 'in [0, 1) of a count', v[name])
            if v['centred'] and v[name]:
                raise ParameterError(name, '0 with centred (centred is the phase 0.5)', v[name])
        radius = POSITIVE.check('pulley_radius', v['pulley_radius'])
        pole = Encoder(
            cpr=v['pole_cpr'], centred=bool(v['centred']), zero_phase=float(v['pole_zero_offset'])
        )
        cart = Encoder(
            cpr=v['cart_cpr'],
            centred=bool(v['centred']),
            scale=radius,
            zero_phase=float(v['cart_zero_offset']),
        )
    return SimConfig(
        system,
        plant,
        x0,
        phys,
        every,
        pole,
        cart,
        NON_NEGATIVE.check('disturbance_bound', v['disturbance_bound']),
        int(v['disturbance_seed']),
        POSITIVE.check('command_timeout', v['command_timeout']),
        bool(v['publish_ground_truth']),
        POSITIVE.check('track_limit', v['track_limit']),
        bool(v['hold_until_command']),
        int(v['wait_for_subscribers']),
        NON_NEGATIVE.check('cart_coulomb', v['cart_coulomb']),
        NON_NEGATIVE.check('cart_viscous', v['cart_viscous']),
        NON_NEGATIVE.check('pole_damping', v['pole_damping']),
        NON_NEGATIVE.check('actuation_delay', v['actuation_delay']),
        NON_NEGATIVE.check('actuation_lag', v['actuation_lag']),
        POSITIVE.check('force_limit', v['force_limit']),
    )


def _finite(a: float) -> bool:
    return a == a and abs(a) != float('inf')
