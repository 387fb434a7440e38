"""``make validate`` / ``pt1300 validate``: the three engines against the Kane core, in numbers.

Runs MuJoCo (projected inverse dynamics), Pinocchio (projected RNEA) and the sympy Lagrangian
against :func:`pt1300_dynamics.inverse_dynamics` on seeded random states of both body sets, with
and without payload, and along the paper's move; drives the MuJoCo prototype along that move with
the Kane feedforward; writes ``docs/VALIDATION.md`` and the Fig-7 style
``docs/validation_fig7.png``.
Exit status 0 when every goal of the report is met, 1 otherwise.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

from ..core.dynamics import inverse_dynamics as kane
from ..core.model import load_robot
from ..core.motion import plan_linear_move
from .compare import PAPER_MOVE, random_states, relative_error

__all__ = ['add_arguments', 'main', 'run']

GOAL_ENGINE = 1e-9  # relative, every state
GOAL_TORQUE = 1e-3  # forward-sim applied torque vs feedforward, relative
GOAL_TRACKING = 1e-4  # rad
PAPER_PEAKS = {2: 0.12, 3: 0.36}  # s, Fig 7: main arm and forearm torque peaks


def add_arguments(parser):
    """Add the ``validate`` options to an :class:`argparse.ArgumentParser`."""
    parser.add_argument('--config', default=None, help='robot YAML (default: the packaged one)')
    parser.add_argument(
        '--states',
        type=int,
        default=1000,
        help='random states per body set and payload case (default 1000)',
    )
    parser.add_argument('--seed', type=int, default=2013, help='random seed (default 2013)')
    parser.add_argument(
        '--sim-dt', type=float, default=1e-4, help='forward-simulation step, s (default 1e-4)'
    )
    parser.add_argument('--out', default='docs', help='output directory (default docs)')
    parser.add_argument('--no-figure', action='store_true', help='skip the PNG')
    return parser


def _engines():
    from . import lagrange, mujoco_model, pinocchio_model

    return {
        'MuJoCo': mujoco_model.inverse_dynamics,
        'Pinocchio': pinocchio_model.inverse_dynamics,
        'Lagrange': lagrange.inverse_dynamics,
    }


def _stats(tau, ref):
    diff = np.abs(tau - ref)
    norm = np.max(np.abs(ref), axis=-1, keepdims=True)
    return {
        'abs': diff.max(axis=0),
        'rel_joint': (diff / norm).max(axis=0),
        'rel': float(relative_error(tau, ref).max()),
    }


def run(config=None, states=1000, seed=2013, sim_dt=1e-4):
    """Compute every comparison; returns a dict the writers below format."""
    from ..core import linkage
    from . import mujoco_model

    base = load_robot(config)
    engines = _engines()
    out = {
        'states': states,
        'seed': seed,
        'random': [],
        'move': [],
        'timing': {},
        'direct': {},
        'regularized': {},
        'loops': {},
    }
    for model in ('full', 'paper'):
        robot = base.with_model(model)
        link = linkage.build_linkage(robot)
        out['loops'][model] = (
            [(link.nodes[c.a].name, link.nodes[c.b].name) for c in link.closures],
            [link.joint_names()[k] for k, _, _ in link.couplings],
        )
        out['regularized'][model] = mujoco_model.build_model(robot).regularized
        q, qd, qdd = random_states(robot, states, seed)
        for payload, label in ((None, f'{robot.payload_mass:g} kg'), (0.0, 'none')):
            ref = kane(robot, q, qd, qdd, payload_mass=payload).total
            for name, fn in engines.items():
                t0 = time.perf_counter()
                tau = fn(robot, q, qd, qdd, payload_mass=payload)
                out['timing'].setdefault(name, 0.0)
                out['timing'][name] += time.perf_counter() - t0
                out['random'].append((name, model, label, _stats(tau, ref)))
            direct = mujoco_model.direct_inverse_dynamics(robot, q, qd, qdd, payload_mass=payload)
            out['direct'][(model, label)] = relative_error(direct, ref)

        traj = plan_linear_move(
            robot, PAPER_MOVE['start'], PAPER_MOVE['goal'], PAPER_MOVE['duration'], dt=1e-3
        )
        m = PAPER_MOVE['payload_mass']
        ref = kane(robot, traj.q, traj.qd, traj.qdd, payload_mass=m).total
        curves = {'Kane': ref}
        for name, fn in engines.items():
            curves[name] = fn(robot, traj.q, traj.qd, traj.qdd, payload_mass=m)
            out['move'].append((name, model, f'{m:g} kg', _stats(curves[name], ref)))
        direct = mujoco_model.direct_inverse_dynamics(
            robot, traj.q, traj.qd, traj.qdd, payload_mass=m
        )
        out['direct'][(model, f"{m:g} kg, paper's move")] = relative_error(direct, ref)
        out.setdefault('curves', {})[model] = (traj.t, curves)

    robot = base.with_model('full')
    traj = plan_linear_move(
        robot, PAPER_MOVE['start'], PAPER_MOVE['goal'], PAPER_MOVE['duration'], dt=sim_dt
    )
    t0 = time.perf_counter()
    sim = mujoco_model.simulate_move(robot, traj, payload_mass=PAPER_MOVE['payload_mass'])
    out['sim_time'] = time.perf_counter() - t0
    out['sim'] = sim
    out['sim_dt'] = sim_dt
    return out


def _peaks(t, tau):
    return {
        j: (
            float(t[np.argmax(np.abs(tau[:, j - 1]))]),
            float(tau[np.argmax(np.abs(tau[:, j - 1])), j - 1]),
        )
        for j in (2, 3)
    }


def _goals(res):
    worst = max(s['rel'] for _, _, _, s in res['random'] + res['move'])
    sim = res['sim']
    return {
        'engines': worst <= GOAL_ENGINE,
        'torque': sim.torque_error <= GOAL_TORQUE,
        'tracking': sim.tracking_error <= GOAL_TRACKING,
    }


def write_markdown(res, path):
    """Write ``VALIDATION.md`` from :func:`run`'s result."""
    sim = res['sim']
    goals = _goals(res)
    lines = [
        '# Validation of the Kane core against independent engines',
        '',
        'Generated by `make validate` (`python -m pt1300_dynamics.validation.report`); do not '
        'edit by hand. Python ' + platform.python_version() + ', ' + ', '.join(_versions()) + '.',
        '',
        'Three engines, each built from the same `config/pt1300.yaml` as the core, compute the',
        'closed-chain joint torques and are compared with `pt1300_dynamics.inverse_dynamics`',
        '(Kane, eq (6)-(7)):',
        '',
        '- **MuJoCo** virtual prototype (`validation/mujoco_model.py`): one MuJoCo body per YAML',
        '  body, hinges of the physical linkage, every parallelogram closed by a site-based',
        '  `<equality><connect>`, contacts off. Torques `tau = G^T qfrc_inverse`, with',
        '  `G = dq_all/dq` the constant loop-closure map (passive angles are differences of q2,',
        '  q3 and 0) and the passive `q, qd, qdd` set exactly from it.',
        '- **Pinocchio** spanning tree (`validation/pinocchio_model.py`), built with `addJoint`',
        '  from the YAML, every loop cut at one joint: `tau = G^T rnea(G q, G qd, G qdd)`.',
        '- **sympy Lagrangian** (`validation/lagrange.py`): `T`, `V` written symbolically from the',
        '  YAML bodies, `M(q)`, `C(q, qd) qd`, `G(q)` by differentiation, lambdified to numpy.',
        '  The issue asks for the `paper` set; the `full` set is derived the same way and listed',
        '  too.',
        '',
        '## Error measure',
        '',
        'For a state with Kane torque `tau_K` and engine torque `tau_E` the **relative error** is',
        '`|tau_E - tau_K|_inf / |tau_K|_inf` (largest joint difference over the largest Kane',
        'torque of that state). Per-joint ratios would blow up where a joint torque is near zero',
        '(tau4 is exactly 0 in the `paper` set, tau1 whenever the waist does not accelerate).',
        'The per-joint columns below are `max |tau_E,j - tau_K,j|` (N*m) and the same divided by',
        '`|tau_K|_inf` of its state. Every figure is the maximum over all states.',
        '',
        f'## Random states ({res["states"]} per body set and payload case, seed {res["seed"]})',
        '',
        'States uniform in the joint limits (elbow angle q3 - q2 inside its limits), velocities '
        'within the velocity limits, accelerations in +-20 rad/s^2.',
        '',
    ]
    lines += _table(res['random'])
    lines += [
        '',
        "## The paper's move",
        '',
        f'`{PAPER_MOVE["start"]}` -> `{PAPER_MOVE["goal"]}` m, T = '
        f'{PAPER_MOVE["duration"]:g} s, modified trapezoid, payload '
        f'{PAPER_MOVE["payload_mass"]:g} kg, 1 ms samples.',
        '',
    ]
    lines += _table(res['move'])
    lines += [
        '',
        '### Peaks (Fig 7)',
        '',
        '| body set | engine | tau2 peak (N*m) | at (s) | tau3 peak (N*m) | at (s) |',
        '|---|---|---:|---:|---:|---:|',
    ]
    for model in ('full', 'paper'):
        t, curves = res['curves'][model]
        for name in ('Kane', 'MuJoCo', 'Pinocchio'):
            pk = _peaks(t, curves[name])
            lines.append(
                f'| {model} | {name} | {pk[2][1]:.1f} | {pk[2][0]:.3f} | {pk[3][1]:.1f} '
                f'| {pk[3][0]:.3f} |'
            )
    pk = _peaks(sim.t, sim.tau_applied)
    lines.append(
        f'| full | MuJoCo forward sim (applied) | {pk[2][1]:.1f} | {pk[2][0]:.3f} | '
        f'{pk[3][1]:.1f} | {pk[3][0]:.3f} |'
    )
    lines.append(
        f'| paper (Zhang et al. 2013, Fig 7) | SolidWorks Motion / Matlab | - | '
        f'{PAPER_PEAKS[2]:.2f} | - | {PAPER_PEAKS[3]:.2f} |'
    )
    lines += [
        '',
        'The peak is the largest `|tau|` over the move. The paper gives only times (its '
        'masses are unknown; the YAML values are assumed), so only the times compare.',
        '![Fig 7 redone](validation_fig7.png)',
        '',
    ]
    lines += [
        '## Forward simulation of the prototype',
        '',
        f'The MuJoCo prototype (`full` set, {PAPER_MOVE["payload_mass"]:g} kg payload) is driven '
        "along the paper's move by the Kane feedforward plus a stiff PD (natural frequency "
        '150 rad/s, critically damped, gains scaled by the Kane mass-matrix diagonal) on the four',
        f'motor joints; Euler integrator, dt = {res["sim_dt"]:g} s, loop constraints with '
        f'solref = ({2 * res["sim_dt"]:g} s, 1) (= 2 dt) and solimp 0.9999. It is held at the '
        'start pose for 0.05 s first, so that the soft loops take up the static load before '
        'the move (otherwise the first milliseconds measure the loops settling, not the model).',
        '',
        '| quantity | measured | goal |',
        '|---|---:|---:|',
        f'| applied torque vs feedforward, max over samples of per-sample relative error | '
        f'{sim.torque_error:.2e} | <= {GOAL_TORQUE:g} |',
        f'| tracking error, max over joints and time (rad) | {sim.tracking_error:.2e} | '
        f'<= {GOAL_TRACKING:g} |',
        f'| largest loop-closure gap (m) | {np.max(sim.loop_error):.1e} | - |',
        f'| wall time of the simulation (s) | {res["sim_time"]:.2f} | - |',
        '',
        '## Reading `qfrc_inverse` directly on the loops is wrong',
        '',
        "Taking MuJoCo's `qfrc_inverse` at the four motor joints (waist, main-arm hinge, "
        'forearm-drive crank hinge, wrist yaw) instead of projecting with `G^T` ignores the '
        'torques the passive joints would need, which the loops route to the motors. Measured on '
        'the same random states, relative error as defined above:',
        '',
        '| body set | payload | min | median | max |',
        '|---|---|---:|---:|---:|',
    ]
    for (model, label), rel in res['direct'].items():
        lines.append(
            f'| {model} | {label} | {100 * rel.min():.1f} % | '
            f'{100 * np.median(rel):.1f} % | {100 * rel.max():.1f} % |'
        )
    t, _ = res['curves']['full']
    lines += [
        '',
        "The brief quoted 77-216 %. Measured here: along the paper's move the direct reading is "
        'off by 120-130 % of the largest torque of every sample; over random states anything from '
        'almost right to about 200 %, depending on how much load the passive joints carry. '
        'With `G^T` the same `qfrc_inverse` agrees to 1e-14 (tables above).',
        '',
        '## Model notes',
        '',
    ]
    for model in ('full', 'paper'):
        loops, couplings = res['loops'][model]
        text = ', '.join(f'{a} - {b}' for a, b in loops)
        lines.append(
            f'- `{model}`: loop closures {text}'
            + (
                f'; coupling(s) {", ".join(couplings)} (the set has no levelling linkage: the core '
                'keeps the end effector level by assumption, MuJoCo by a joint equality)'
                if couplings
                else ''
            )
            + '.'
        )
        if res['regularized'][model]:
            lines.append(
                f'  MuJoCo rejects moving bodies with mass or inertia below mjMINVAL; '
                f'{", ".join(res["regularized"][model])} got 1e-12 kg / kg*m^2 '
                '(massless carriers, point masses on their own hinge). The effect is '
                'of that order, far below the goals; Pinocchio and sympy need none.'
            )
    lines += [
        '',
        '## Goals',
        '',
        f'- Kane vs MuJoCo, Pinocchio, Lagrange <= {GOAL_ENGINE:g} relative on every state: '
        + ('met' if goals['engines'] else '**not met**'),
        f'- forward-sim applied torque within {GOAL_TORQUE:g}: '
        + ('met' if goals['torque'] else '**not met**'),
        f'- tracking error <= {GOAL_TRACKING:g} rad: '
        + ('met' if goals['tracking'] else '**not met**'),
        '',
        'Engine wall time over all random states (Lagrange includes the symbolic derivation '
        'and lambdify of each body set): '
        + ', '.join(f'{k} {v:.2f} s' for k, v in res['timing'].items())
        + '.',
        '',
        'The same comparisons with fewer states run in `make test` '
        '(`test/test_validation_*.py`), including copies of the YAML with one body mass changed, '
        'which the engines must then disagree on with the unchanged Kane torques.',
        '',
    ]
    path.write_text('\n'.join(lines), encoding='utf-8')


def _table(rows):
    out = [
        '| engine | body set | payload | max rel | abs tau1 | abs tau2 | abs tau3 | abs tau4 '
        '| rel tau1 | rel tau2 | rel tau3 | rel tau4 |',
        '|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|',
    ]
    for name, model, label, s in rows:
        out.append(
            f'| {name} | {model} | {label} | {s["rel"]:.1e} | '
            + ' | '.join(f'{x:.1e}' for x in s['abs'])
            + ' | '
            + ' | '.join(f'{x:.1e}' for x in s['rel_joint'])
            + ' |'
        )
    return out


def _versions():
    import mujoco
    import pinocchio
    import sympy

    return [
        f'MuJoCo {mujoco.__version__}',
        f'Pinocchio {pinocchio.__version__}',
        f'sympy {sympy.__version__}',
        f'numpy {np.__version__}',
    ]


def write_figure(res, path):
    """Fig 7 redone: tau2 and tau3 over the paper's move, every engine and the forward sim."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t, curves = res['curves']['full']
    sim = res['sim']
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for ax, j in zip(axes, (2, 3)):
        ax.plot(t, curves['Kane'][:, j - 1], 'k-', lw=2.5, label='Kane (core)')
        ax.plot(t, curves['MuJoCo'][:, j - 1], 'C1--', lw=1.5, label='MuJoCo $G^T$qfrc_inverse')
        ax.plot(t, curves['Pinocchio'][:, j - 1], 'C0:', lw=2, label='Pinocchio $G^T$rnea')
        ax.plot(
            sim.t,
            sim.tau_applied[:, j - 1],
            'C3-',
            lw=0.8,
            alpha=0.8,
            label='MuJoCo forward sim, applied',
        )
        tp, vp = _peaks(t, curves['Kane'])[j]
        ax.plot([tp], [vp], 'ko')
        ax.annotate(
            f'peak {vp:.0f} N m at {tp:.3f} s',
            (tp, vp),
            textcoords='offset points',
            xytext=(10, -14),
        )
        ax.axvline(
            PAPER_PEAKS[j],
            color='0.5',
            lw=1,
            ls='-.',
            label=f"paper's peak time {PAPER_PEAKS[j]:.2f} s",
        )
        ax.set_ylabel(f'$\\tau_{j}$ (N m)')
        ax.set_title({2: 'main arm', 3: 'forearm (drive crank)'}[j])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc='best')
    axes[-1].set_xlabel('t (s)')
    fig.suptitle(
        "PT1300, paper's move [1.8, 0, 0.8] -> [1.8, 0, 1.5] m, 1 s, 300 kg (full body set)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    """Entry point of ``make validate``; returns 0 when every goal is met."""
    parser = add_arguments(
        argparse.ArgumentParser(prog='pt1300 validate', description=__doc__.splitlines()[0])
    )
    args = parser.parse_args(argv)
    if args.states < 1:
        parser.error(f'--states must be >= 1, got {args.states}')
    t0 = time.perf_counter()
    res = run(args.config, args.states, args.seed, args.sim_dt)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_markdown(res, out / 'VALIDATION.md')
    if not args.no_figure:
        write_figure(res, out / 'validation_fig7.png')
    goals = _goals(res)
    worst = max(s['rel'] for _, _, _, s in res['random'] + res['move'])
    print(f'engines: worst relative difference {worst:.2e} (goal {GOAL_ENGINE:g})')
    print(
        f'forward sim: torque {res["sim"].torque_error:.2e} (goal {GOAL_TORQUE:g}), '
        f'tracking {res["sim"].tracking_error:.2e} rad (goal {GOAL_TRACKING:g})'
    )
    print(f'wrote {out / "VALIDATION.md"} in {time.perf_counter() - t0:.1f} s')
    return 0 if all(goals.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
