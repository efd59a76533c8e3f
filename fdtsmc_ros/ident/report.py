"""What ``fdtsmc identify`` shows and writes: the table, the params YAML, the figure.

The YAML has the two sections a user loads directly: ``fdtsmc_controller`` (the law's
m_c, m_p, L, friction compensation where the base file uses it or it is asked for, the
observer's model-error force where it uses the observer, and the swing-up's friction
compensation always) and
``cartpole_sim`` (the identified plant, for rehearsing on it). With a base params file
(``--params``) every other section and value of it is kept. An unidentifiable parameter
keeps the base (or Table 1) value and is named in the header comment.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from fdtsmc_ros.ident.fit import SE_INFLATION, FitResult
from fdtsmc_ros.ident.model import PARAMS, UNITS
from fdtsmc_ros.model.names import CONTROLLER_NODE as CONTROLLER
from fdtsmc_ros.params import files

SIM = 'cartpole_sim'  # sim_node's node name

LABELS = {
    'm_c': 'cart mass m_c',
    'm_p': 'pole mass m_p',
    'L': 'pole half-length L',
    'cart_coulomb': 'cart Coulomb friction',
    'cart_viscous': 'cart viscous friction',
    'pole_damping': 'pivot damping',
    'delay': 'effort-to-motion delay',
    'pole_offset': 'pole encoder zero error',
}
SCALE = {'delay': (1e3, 'ms'), 'pole_offset': (1e3, 'mrad')}
SIM_NAMES = {
    'm_c': 'm_c',
    'm_p': 'm_p',
    'L': 'L',
    'cart_coulomb': 'cart_coulomb',
    'cart_viscous': 'cart_viscous',
    'pole_damping': 'pole_damping',
    'delay': 'actuation_delay',
}


# The balancing law compensates 90 % of the identified Coulomb friction: on the family with
# each rig identified (docs/guides/swing_up.md) full compensation left 15 of 144 rigs outside the
# tight criteria (mostly the effort budget: its tanh switches on the estimate's noise), 90 %
# left 7 (both with observer_force 1.0).
BALANCE_COULOMB_FRACTION = 0.9
# The observer's model-error force (observer_force, rms N) for an identified model: the
# shipped 1.0 N allows for the family's 25 % model error, an identified model misses far
# less, and trusting it more smooths the estimate the law acts on. On the identified family
# (docs/guides/swing_up.md, 144 rigs) 1.0 left 8 outside the tight criteria, 0.3 4, 0.5 2, 0.6 2,
# 0.7 1: the middle of the plateau.
IDENTIFIED_OBSERVER_FORCE = 0.6
# The controller's parameters identify writes: {parameter: (fit parameter, scale, decimals)}:
# the law's model as the sim section has it, the balancing law's friction compensation
# (Coulomb at BALANCE_COULOMB_FRACTION) and the swing-up's (the whole identified friction).
# params_yaml, --apply (applied_values) and the interval comments read this one table.
CONTROLLER_NAMES = {
    'm_c': ('m_c', 1.0, 6),
    'm_p': ('m_p', 1.0, 6),
    'L': ('L', 1.0, 6),
    'friction_coulomb': ('cart_coulomb', BALANCE_COULOMB_FRACTION, 4),
    'friction_viscous': ('cart_viscous', 1.0, 4),
    'swing_up_friction_coulomb': ('cart_coulomb', 1.0, 4),
    'swing_up_friction_viscous': ('cart_viscous', 1.0, 4),
}


# A ROS params file as a mapping of node sections; ValueError (one line) if it is not. The
# package's one reader of a whole params file (params.files), under the name callers know.
read_params_file = files.load_yaml


def _fmt(k: str, v: float) -> tuple[str, str]:
    s, unit = SCALE.get(k, (1.0, UNITS[k]))
    return f'{v * s:.4g}', unit


def status(res: FitResult, k: str) -> str:
    """'identified' (95 % interval within the goal), 'held at nominal' or 'WIDER THAN GOAL'."""
    if k in res.held:
        return 'held at nominal'
    return 'identified' if res.identified[k] else 'WIDER THAN GOAL'


def table(res: FitResult, truth: dict[str, float] | None = None) -> str:
    """Estimate, 95 % interval, status; the truth and error when known."""
    head = f'{"parameter":26s} {"estimate":>10s} {"95 % interval":>21s} {"unit":6s} {"status":15s}'
    if truth:
        head += f' {"truth":>10s} {"error":>8s} {"inside":>6s}'
    lines = [head, '-' * len(head)]
    for k in PARAMS:
        v, se = res.values[k], res.se[k]
        est, unit = _fmt(k, v)
        lo, hi = res.interval(k)
        ci = f'[{_fmt(k, lo)[0]}, {_fmt(k, hi)[0]}]' if k not in res.held else '(held)'
        line = f'{LABELS[k]:26s} {est:>10s} {ci:>21s} {unit:6s} {status(res, k):15s}'
        if truth and k in truth:
            tv = truth[k]
            err = v - tv
            rel = f'{100 * err / tv:+.1f}%' if abs(tv) > 1e-12 else f'{_fmt(k, err)[0]}'
            inside = '-' if k in res.held else ('yes' if abs(err) <= 2 * se else 'NO')
            line += f' {_fmt(k, tv)[0]:>10s} {rel:>8s} {inside:>6s}'
        lines.append(line)
    f, tr = res.fit_pct, res.train_fit_pct
    n_held = len(res.held_out)

    def pct(x: float) -> str:
        return f'{x:.1f} %' if math.isfinite(x) else 'n/a (it did not move)'

    lines.append('')
    lines.append(
        f'fit on {n_held} held-out windows of {res.windows.steps * res.windows.h:.3g} s '
        f'(predicted vs measured, 100 % = exact): pole {pct(f["pole"])}, cart '
        f'{pct(f["cart"])}  (training windows: pole {pct(tr["pole"])}, cart {pct(tr["cart"])})'
    )
    lines.append(INTERVAL_NOTE)
    return '\n'.join(lines)


INTERVAL_NOTE = (
    '95 % intervals: +-2 SE, the cluster-robust sandwich over the fitted windows, each SE x '
    + '/'.join(sorted({f'{f:g}' for f in SE_INFLATION.values()}))
    + ' (calibrated on rehearsed family draws, checked on others: '
    'docs/results/identification.md); they assume windows independent of each other and '
    'the model right (plant, Coulomb law, a pure delay), and are conditional on any held '
    'value'
)


def params_yaml(
    res: FitResult,
    base: dict | None = None,
    compensation: bool = False,
    source: str = '',
) -> tuple[str, list[str]]:
    """(YAML text, notes): the base file with the identified values written in.

    Each written value carries its 95 % interval as a comment on its line. (``--apply``,
    which changes the plant and friction only and keeps the file's text: apply_params.)
    """
    from fdtsmc_ros.control.config import PARAM_NAMES, SIM_PARAMS

    data = yaml.safe_load(yaml.safe_dump(base, sort_keys=False)) if base else {}
    # The blocks as the base file keys them (a new file's: /**/, any namespace).
    ctl = files.block(data, CONTROLLER)
    sim = files.block(data, SIM)
    keys = {CONTROLLER: files.node_key(data, CONTROLLER), SIM: files.node_key(data, SIM)}
    notes = []
    v = dict(res.values)
    for k in PARAMS:
        if k in res.held:
            notes.append(f'{k} held at nominal: {v[k]:g} written')
        elif not res.identified[k] and k in SIM_NAMES:
            notes.append(
                f'{k} written as estimated, {v[k]:g}, but its 95 % interval is wider than '
                'the goal (the notes above say why and what would pin it)'
            )

    def write(*names: str) -> None:
        for name in names:
            k, scale, decimals = CONTROLLER_NAMES[name]
            ctl[name] = round(scale * v[k], decimals)

    ctl.setdefault('system', 'cartpole')
    write('m_c', 'm_p', 'L')
    uses = any(
        float(ctl.get(n, 0.0) or 0.0) > 0.0 for n in ('friction_coulomb', 'friction_viscous')
    )
    if (compensation or uses) and 'friction_coulomb' in PARAM_NAMES:
        write('friction_coulomb', 'friction_viscous')
        notes.append(
            f'friction compensation set to the identified cart friction (Coulomb '
            f'{BALANCE_COULOMB_FRACTION:.0%} of it)'
        )
    elif 'friction_coulomb' in PARAM_NAMES:
        notes.append(
            'friction compensation left as it was (--friction-compensation sets '
            'friction_coulomb / friction_viscous to the identified values)'
        )
    if ctl.get('estimator') == 'observer' and 'observer_force' in PARAM_NAMES:
        # Trust the identified model at least as much as the file did: a set tuned with a
        # smaller force (config/rig_fdtsmc12.yaml: 0.146 N) keeps it, its gains were tuned on it.
        was = ctl.get('observer_force')
        if was is None or float(was) > IDENTIFIED_OBSERVER_FORCE:
            ctl['observer_force'] = IDENTIFIED_OBSERVER_FORCE
            notes.append(
                f'observer_force {IDENTIFIED_OBSERVER_FORCE:g}: the identified model '
                'misses less force than the nominal one'
            )
    if 'swing_up_friction_coulomb' in PARAM_NAMES:
        # The swing-up always compensates friction (its default is the family's middle), and
        # its catch prediction runs the friction it compensates: both want this rig's own.
        write('swing_up_friction_coulomb', 'swing_up_friction_viscous')
        notes.append('swing-up friction compensation set to the identified cart friction')
    known = {p.name for p in SIM_PARAMS}
    sim.setdefault('system', 'cartpole')
    for k, name in SIM_NAMES.items():
        if name in known:
            sim[name] = round(max(0.0, v[k]), 6)
    if 'actuation_lag' in known:
        sim['actuation_lag'] = 0.0  # folded into the identified delay
    head = [
        f'# Identified by fdtsmc identify from {source}'
        if source
        else '# Identified by fdtsmc identify',
        '# '
        + ', '.join(
            f'{k} {_fmt(k, res.values[k])[0]} +- {_fmt(k, 2 * res.se[k])[0]} {_fmt(k, 0)[1]}'
            for k in PARAMS
            if k in SIM_NAMES
        ),
    ]
    head += [f'# {n}' for n in notes]
    head.append(f'# {INTERVAL_NOTE}')
    comments = {keys[node]: c for node, c in _yaml_intervals(res).items()}
    body = _annotate(yaml.safe_dump(data, sort_keys=False), comments)
    return '\n'.join(head) + '\n' + body, notes


def _yaml_intervals(res: FitResult) -> dict[str, dict[str, str]]:
    """{section: {key: comment}}: the 95 % interval of each value identify writes."""

    def ci(k: str, scale: float = 1.0) -> str:
        if k in res.held:
            return 'held at nominal (not identified)'
        lo, hi = res.interval(k)
        wide = '' if res.identified[k] else ', WIDER THAN GOAL'
        return f'95 % [{scale * lo:.5g}, {scale * hi:.5g}]{wide}'

    ctl = {name: ci(k, scale) for name, (k, scale, _) in CONTROLLER_NAMES.items()}
    ctl['friction_coulomb'] += (
        f' ({BALANCE_COULOMB_FRACTION:.0%} of the identified Coulomb friction)'
    )
    sim = {name: ci(k) for k, name in SIM_NAMES.items()}
    return {CONTROLLER: ctl, SIM: sim}


def _annotate(text: str, comments: dict[str, dict[str, str]]) -> str:
    """``text`` (a safe_dump of node sections) with ``comments`` at the end of their lines."""
    out, section = [], None
    for line in text.splitlines():
        if line and not line.startswith(' '):
            section = line.rstrip(':').strip('\'"')
        key = line.strip().split(':', 1)[0]
        note = (comments.get(section) or {}).get(key)
        if note and line.startswith('    ') and not line.startswith('     ') and ':' in line:
            line = f'{line}  # {note}'
        out.append(line)
    return '\n'.join(out) + '\n'


def intervals_yaml(res: FitResult, source: str = '') -> str:
    """The side file: every fitted value with its 95 % interval, SE, status and why."""
    rows = {}
    for k in PARAMS:
        lo, hi = res.interval(k)
        rows[k] = {
            'value': float(res.values[k]),
            'ci95': [float(lo), float(hi)],
            'se': float(res.se[k]),
            'unit': UNITS[k],
            'status': status(res, k),
        }
    notes = [n for n in res.notes]
    data = {
        'source': source,
        'intervals': rows,
        'assumptions': INTERVAL_NOTE,
        'notes': notes,
        'held_out_fit_pct': {k: float(x) for k, x in res.fit_pct.items()},
    }
    return '# fdtsmc identify: 95 % intervals of the fitted values\n' + yaml.safe_dump(
        data, sort_keys=False, width=1000
    )


def changes(base: dict, new: dict) -> list[str]:
    """'section.key old -> new' for every value that differs (added ones too).

    Sections as the files key them (params.files.split: plain, ``/**/``, nested alike).
    """
    a_all = {sec.key: sec.values for sec in files.split(base)}
    b_all = {sec.key: sec.values for sec in files.split(new)}
    out = []
    for sec in sorted(set(a_all) | set(b_all)):
        a, b = a_all.get(sec, {}), b_all.get(sec, {})
        for k in list(a) + [k for k in b if k not in a]:
            if a.get(k, None) != b.get(k, None):
                old = a.get(k, '(unset)')
                out.append(f'{sec}.{k}: {old} -> {b.get(k, "(removed)")}')
    return out


def applied_values(res: FitResult) -> tuple[dict[tuple[str, str], tuple[float, str]], list[str]]:
    """What ``--apply`` writes: {(node, parameter): (value, comment)}, and what it keeps.

    The plant and its friction only: the controller's model (m_c, m_p, L) and friction
    compensation (balancing: friction_coulomb at BALANCE_COULOMB_FRACTION of the Coulomb
    friction, friction_viscous; swing-up: swing_up_friction_*), the sim's plant, friction,
    pivot damping and delay (its lag folded into the delay). A parameter held at nominal is
    not written (the file keeps its value); one wider than the goal is, with a warning.
    """
    from fdtsmc_ros.control.config import PARAM_NAMES, SIM_PARAMS

    sim_known = {q.name for q in SIM_PARAMS}
    out: dict[tuple[str, str], tuple[float, str]] = {}
    kept = []

    def ci(k: str, scale: float = 1.0) -> str:
        lo, hi = res.interval(k)
        return f'{status(res, k)}, 95 % [{scale * lo:.5g}, {scale * hi:.5g}]'

    def put(node: str, name: str, k: str, scale: float = 1.0, digits: int = 6) -> None:
        known = PARAM_NAMES if node == 'fdtsmc_controller' else sim_known
        if name not in known:
            return
        if k in res.held:
            kept.append(f'{node}.{name} kept as it was: {k} held at nominal (the notes say why)')
            return
        if not res.identified[k]:
            kept.append(
                f"{node}.{name} written as estimated, but {k}'s 95 % interval is wider "
                'than the goal (the notes say why and what would pin it)'
            )
        out[(node, name)] = (round(max(0.0, scale * res.values[k]), digits), ci(k, scale))

    ctl = 'fdtsmc_controller'
    for name, (k, scale, decimals) in CONTROLLER_NAMES.items():
        put(ctl, name, k, scale, decimals)
    for k, name in SIM_NAMES.items():
        put('cartpole_sim', name, k, 1.0, 6)
    if ('cartpole_sim', 'actuation_delay') in out and 'actuation_lag' in sim_known:
        out[('cartpole_sim', 'actuation_lag')] = (0.0, 'folded into the identified delay')
    return out, kept


def _scalar(v: float) -> str:
    """``v`` as YAML writes a float (1.0e-05, not 1e-05, which YAML 1.1 reads as text)."""
    return yaml.safe_dump(float(v), default_flow_style=True).splitlines()[0]


def edit_params_text(text: str, values: dict[tuple[str, str], tuple[float, str]]) -> str:
    """``text`` (a params file) with ``values`` set in place, every other line as it was.

    A key present in its node's ``ros__parameters`` block gets its new value and
    ``comment`` (the line's old comment goes: it was about the old value); a missing key is
    added at the end of the block; a missing node is appended. ValueError when the file is
    not laid out as block YAML with one ``ros__parameters`` block per node, or when the
    result does not load to the base with exactly ``values`` changed.
    """
    import re

    lines = text.splitlines()
    base = yaml.safe_load(text) or {}
    # node -> (index of its ros__parameters line, indent of its keys, last key line)
    blocks: dict[str, list] = {}
    node = None
    for i, line in enumerate(lines):
        if not line.strip() or line.lstrip().startswith('#'):
            continue
        m = re.match(r'^(\S[^:#]*):\s*(#.*)?$', line)
        if m:
            node = m.group(1).strip().strip('\'"')  # the key: 'ctl', '/**/ctl', "/**/ctl"
            continue
        if line[:1] not in (' ', '\t'):
            node = None
            continue
        if node is None:
            continue
        m = re.match(r'^(\s+)ros__parameters:\s*(#.*)?$', line)
        if m:
            blocks[node] = [i, None, i, len(m.group(1))]
            continue
        b = blocks.get(node)
        if b is not None:
            indent = len(line) - len(line.lstrip())
            if indent > b[3]:
                if b[1] is None:
                    b[1] = indent
                b[2] = i
    edits: dict[int, str] = {}
    inserts: dict[int, list[str]] = {}
    appended: dict[str, list[str]] = {}
    for (node, key), (value, comment) in values.items():
        top = files.node_key(base, node)  # as the file keys it; a new block in its style
        b = blocks.get(top)
        item = f'{key}: {_scalar(value)}  # {comment}'
        if b is None:
            if isinstance(base.get(top), dict):
                raise ValueError(f'{top}: no block "ros__parameters:" to edit in place')
            appended.setdefault(top, []).append(item)
            continue
        indent = b[1] if b[1] is not None else b[3] + 2
        pattern = re.compile(rf'^\s{{{indent}}}{re.escape(key)}:\s')
        hit = [j for j in range(b[0] + 1, b[2] + 1) if pattern.match(lines[j] + ' ')]
        if len(hit) > 1:
            raise ValueError(f'{node}.{key} is set more than once')
        if hit:
            edits[hit[0]] = ' ' * indent + item
        else:
            inserts.setdefault(b[2], []).append(' ' * indent + item)
    out = []
    for i, line in enumerate(lines):
        out.append(edits.get(i, line))
        out.extend(inserts.get(i, []))
    for node, items in appended.items():
        out += ['', f'{node}:', '  ros__parameters:'] + ['    ' + it for it in items]
    new_text = '\n'.join(out) + '\n'
    new = yaml.safe_load(new_text) or {}
    expect = yaml.safe_load(yaml.safe_dump(base))
    for (node, key), (value, _) in values.items():
        files.block(expect, node)[key] = value
    if new != expect:
        raise ValueError('the edited file does not load as the base with only the new values')
    return new_text


def apply_params(
    res: FitResult, base_text: str, source: str = ''
) -> tuple[str, list[str], list[str]]:
    """(new file text, what changed, what was kept): ``fdtsmc identify --apply``."""
    values, kept = applied_values(res)
    base = yaml.safe_load(base_text) or {}
    text = edit_params_text(base_text, values)
    head = (
        f'# fdtsmc identify --apply: the plant and friction identified from {source or "a bag"}'
        ' written in; every other value as it was\n'
    )
    changed = []
    for (node, key), (value, comment) in values.items():
        old = files.section(base, node, required=False).get(key, '(unset)')
        if old != value:
            changed.append(f'{node}.{key}: {old} -> {_scalar(value)} ({comment})')
    return head + text, changed, kept


def plot(res: FitResult, path: Path, title: str = '') -> None:
    """Measured against predicted counts on held-out windows, and the residuals."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    g = res.grid
    stride = max(1, round(g.dt / res.windows.h))
    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    idx = res.held_out[:6] if len(res.held_out) else np.arange(min(6, len(res.sim)))
    for n, w in enumerate(idx):
        s = res.windows.start[w] // stride
        t = (g.t[s : s + res.sim.shape[1]] - g.t[0])[: res.sim.shape[1]]
        k = len(t)
        for j in range(2):
            ax[j].plot(t, res.meas[w, :k, j], 'k', lw=0.8, label='measured' if n == 0 else None)
            ax[j].plot(t, res.sim[w, :k, j], 'C1', lw=0.9, label='predicted' if n == 0 else None)
            scale = 1e3 if j == 1 else 1.0
            ax[2 + j].plot(t, scale * (res.sim[w, :k, j] - res.meas[w, :k, j]), 'C0', lw=0.7)
    q = (g.q_pole, 1e3 * g.q_cart)
    for j in range(2):
        if q[j]:
            for sgn in (-0.5, 0.5):
                ax[2 + j].axhline(sgn * q[j], color='0.5', lw=0.6, ls='--')
    ax[0].set_ylabel('pole angle (rad)')
    ax[1].set_ylabel('cart (m)')
    ax[2].set_ylabel('pole pred - meas (rad)')
    ax[3].set_ylabel('cart pred - meas (mm)')
    ax[3].set_xlabel(
        't (s): held-out windows (never fitted), each from its start; dashed: half a count'
    )
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(loc='upper right')
    fig.suptitle(
        title
        or f'fdtsmc identify: held-out fit pole {res.fit_pct["pole"]:.1f} %, '
        f'cart {res.fit_pct["cart"]:.1f} %'
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_intervals(
    res: FitResult, path: Path, truth: dict[str, float] | None = None, title: str = ''
) -> None:
    """Each parameter's 95 % interval relative to its estimate, against its goal."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    keys = [k for k in PARAMS if k != 'pole_offset']
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, k in enumerate(keys):
        v = res.values[k]
        ref = abs(v) if abs(v) > 1e-12 else 1.0
        hw = 2.0 * res.se[k] / ref * 100
        lim = res.limit(k) / ref * 100
        colour = 'C2' if res.identified[k] else ('0.5' if k in res.held else 'C3')
        ax.errorbar(i, 0.0, yerr=hw, fmt='o', color=colour, capsize=5)
        ax.plot([i - 0.3, i + 0.3], [lim, lim], 'k:', lw=0.8)
        ax.plot([i - 0.3, i + 0.3], [-lim, -lim], 'k:', lw=0.8)
        if truth and k in truth:
            ax.plot(i, (truth[k] - v) / ref * 100, 'kx')
    short = {'cart_coulomb': 'F_c', 'cart_viscous': 'b_c', 'pole_damping': 'b_p'}
    ax.set_xticks(range(len(keys)), [short.get(k, k) for k in keys])
    ax.set_ylabel('% of the estimate')
    ax.set_yscale('symlog', linthresh=1.0)
    ax.grid(alpha=0.3)
    ax.set_title(
        title
        or '95 % intervals (green: identified, red: wider than the goal, grey: held); '
        'dotted: the goal'
        + ('; x: truth' if truth else ''),
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


HANGING = [math.pi, 0.0, 0.0, 0.0]  # sim_node's x0 for an excitation: the pole at rest


def sim_params_of(case) -> dict:
    """The ``cartpole_sim`` parameters that put a family case (RigCase) in sim_node.

    Its plant, delay, lag and encoder zeros, the pole hanging, no disturbance, whole counts
    at 1 kHz; only parameters sim_node declares (control.config.SIM_PARAMS); plain floats,
    so that YAML writes them. truth_from_sim_params is the inverse.
    """
    from fdtsmc_ros.control.config import SIM_PARAMS

    p = case.plant
    values = {
        'system': 'cartpole',
        'm_c': p.m_c,
        'm_p': p.m_p,
        'L': p.L,
        'g': p.g,
        'x0': HANGING,
        'physics_rate_hz': 1000.0,
        'publish_rate_hz': 1000.0,
        'quantize': True,
        'pole_cpr': 500,
        'cart_cpr': 500,
        'pulley_radius': 0.0125,
        'disturbance_bound': 0.0,
        'track_limit': 0.5,
        'command_timeout': 0.05,
        'cart_coulomb': p.cart_coulomb,
        'cart_viscous': p.cart_viscous,
        'pole_damping': p.pole_damping,
        'actuation_delay': case.delay,
        'actuation_lag': case.lag,
        # a zero error is a fraction of a count, [0, 1)
        'pole_zero_offset': min(case.pole_zero_offset, 0.999999),
        'cart_zero_offset': min(case.cart_zero_offset, 0.999999),
    }
    known = {q.name for q in SIM_PARAMS}
    return {
        k: float(v) if isinstance(v, np.floating) else v for k, v in values.items() if k in known
    }


def default_sim_params() -> dict:
    """cartpole_sim parameters of the family's realistic rig, pole hanging, no disturbance."""
    from fdtsmc_ros.model.family import realistic_rig

    return sim_params_of(realistic_rig())


def case_truth(case, extra_delay: float = 0.0) -> dict[str, float]:
    """What identify should find for a family ``case``: its plant, and its delay.

    The delay is transport plus lag plus ``extra_delay`` (what the path adds: a physics
    tick's wait, the emulator's step).
    """
    p = case.plant
    return {
        'm_c': p.m_c,
        'm_p': p.m_p,
        'L': p.L,
        'cart_coulomb': p.cart_coulomb,
        'cart_viscous': p.cart_viscous,
        'pole_damping': p.pole_damping,
        'delay': case.delay + case.lag + extra_delay,
    }


def truth_from_sim_params(sim: dict, physics_hz: float = 1000.0) -> dict[str, float]:
    """What identification should find on a sim_node plant.

    Its parameters, and as the delay its transport delay plus the lag plus half a physics
    step (a command waits for the next tick).
    """
    from fdtsmc_ros.control.config import SIM_DEFAULTS

    v = {**SIM_DEFAULTS, **sim}
    rate = float(v.get('physics_rate_hz', physics_hz))
    return {
        'm_c': float(v['m_c']),
        'm_p': float(v['m_p']),
        'L': float(v['L']),
        'cart_coulomb': float(v.get('cart_coulomb', 0.0)),
        'cart_viscous': float(v.get('cart_viscous', 0.0)),
        'pole_damping': float(v.get('pole_damping', 0.0)),
        'delay': float(v.get('actuation_delay', 0.0))
        + float(v.get('actuation_lag', 0.0))
        + 0.5 / rate,
    }


def tolerance_met(k: str, est: float, truth: float) -> bool:
    """The issue's goal for one parameter: |error| within fit.goal_limit of the truth.

    5 % masses and length, friction 20 % or 0.05 N / 0.1 N s/m absolute, delay 2 ms
    (pivot damping: 20 % or 3e-4 N m s, our choice).
    """
    from fdtsmc_ros.ident.fit import goal_limit

    return math.isfinite(est) and abs(est - truth) <= goal_limit(k, truth)


def family_yaml(res: FitResult, base_family: dict | None = None) -> str:
    """A rig family centred on the identified plant, for ``fdtsmc tune --family``.

    Masses and length: nominal the estimate, spread the larger of its 95 % interval
    (relative) and 2 %. Friction, damping and delay: their 95 % interval (clipped at 0).
    The rest (encoder zeros, pole start, track, sensing) as in the package family.
    """
    from fdtsmc_ros.model.family import FAMILY_FILE
    from fdtsmc_ros.params.resources import config_file

    fam = base_family or yaml.safe_load(config_file(FAMILY_FILE).read_text(encoding='utf-8'))
    fam = dict(fam)
    v, se = res.values, res.se
    fam['nominal'] = {
        **(fam.get('nominal') or {}),
        **{k: round(v[k], 5) for k in ('m_c', 'm_p', 'L')},
    }
    fam['spread'] = {
        k: round(min(0.5, max(0.02, 2 * se[k] / v[k])), 4) for k in ('m_c', 'm_p', 'L')
    }
    ranges = dict(fam.get('ranges') or {})
    for k, name in (
        ('cart_coulomb', 'cart_coulomb'),
        ('cart_viscous', 'cart_viscous'),
        ('pole_damping', 'pole_damping'),
        ('delay', 'delay'),
    ):
        lo, hi = max(0.0, v[k] - 2 * se[k]), max(0.0, v[k] + 2 * se[k])
        ranges[name] = [round(lo, 6), round(hi, 6)]
    ranges['lag'] = [0.0, 0.0]  # folded into the identified delay
    fam['ranges'] = ranges
    return (
        '# A rig family centred on the plant fdtsmc identify found (95 % intervals):\n'
        '# fdtsmc tune --family THIS_FILE ...\n' + yaml.safe_dump(fam, sort_keys=False)
    )
