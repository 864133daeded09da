#!/usr/bin/env python3
"""The n-X tendon arm in MuJoCo, checked against xneck and timed against it in one invocation.

The same mechanism as docs/model.md, built the way a general engine builds it: every bar is a
body, each anti-parallelogram's loop is closed by an equality `connect`, the tendons are spatial
tendons through the pivots and the springs are tendon springs. With pulley radius 0 and pivot
friction 0 both models describe the same physics, so the script first checks MuJoCo's [20, 10] N
step response against `xneck simulate open-loop` (the same parameters), then times MuJoCo's RK4
step with the loop in C (`mj_step(model, data, nstep)`) and xneck's with its criterion bench,
back to back, several times, and prints each same-run ratio.

    pip install mujoco          # a peer, not a build dependency
    python3 bench/peers/mujoco_arm.py                 # n = 2 and 6, 3 rounds
    python3 bench/peers/mujoco_arm.py --joints 2 --rounds 5

Run from the repository root; it calls `cargo run` and `cargo bench` itself.
"""

import argparse
import csv
import math
import os
import re
import subprocess
import sys
import tempfile
import time

import mujoco

# docs/model.md's defaults, with the two terms MuJoCo's straight tendons and frictionless hinges
# do not have set to zero in both models.
BAR_M = 0.05
DIAGONAL_M = 0.1
TOP_BAR_MASS_KG = 0.162
DIAGONAL_MASS_KG = 0.026
SPRING_N_PER_M = 600.0
SPRING_FREE_LENGTH_M = 0.044963408672448
STEP_S = 1e-4
TENSIONS_N = (20.0, 10.0)  # from t = 0; the arm starts at rest in the [10, 10] N equilibrium, alpha = 0
SHARED_PARAMS = """pulley_radius_m = 0.0
pivot_friction_nm_s_per_rad = 0.0
"""


def rod(mass, length, centre):
    """A uniform rod's inertial element: only Izz acts, every hinge is about z."""
    i = mass * length**2 / 12.0
    return (f'<inertial pos="{centre[0]:.17g} {centre[1]:.17g} 0" mass="{mass}" '
            f'diaginertia="{i * 1e-3:.17g} {i:.17g} {i:.17g}"/>')


def mjcf(joints):
    """MJCF of `joints` stacked X-joints at alpha = 0 (every body frame aligned with the world)."""
    b, length = BAR_M, DIAGONAL_M
    s = math.sqrt(length**2 - b**2)  # side length at alpha = 0
    bodies = []
    equalities = []

    def joint(i):
        # Joint i's base bar runs from A_i to B_i; A_i is at the left end of the body holding it.
        # d{i}a: crossed bar A_i -> E_i (carries the top bar); d{i}b: crossed bar B_i -> D_i,
        # its end D_i connected to the top bar's left end.
        top = (f'<body name="top{i}" pos="{b} {s} 0"><joint name="e{i}" type="hinge" axis="0 0 1"/>'
               f'{rod(TOP_BAR_MASS_KG, b, (-b / 2, 0))}'
               f'<site name="D{i}" pos="{-b} 0 0"/><site name="E{i}" pos="0 0 0"/>'
               + (joint(i + 1) if i < joints else '') + '</body>')
        left = (f'<body name="d{i}a" pos="{{ax}} 0 0"><joint name="a{i}" type="hinge" axis="0 0 1"/>'
                f'{rod(DIAGONAL_MASS_KG, length, (b / 2, s / 2))}{top}</body>')
        right = (f'<body name="d{i}b" pos="{{bx}} 0 0"><joint name="b{i}" type="hinge" axis="0 0 1"/>'
                 f'{rod(DIAGONAL_MASS_KG, length, (-b / 2, s / 2))}</body>')
        equalities.append(f'<connect body1="d{i}b" body2="top{i}" anchor="{-b} {s} 0"/>')
        # Inside top{i-1} the base bar's left pivot is at x = -b, its right pivot at 0; on the
        # world it is centred.
        ax, bx = ((-b / 2, b / 2) if i == 1 else (-b, 0.0))
        return left.format(ax=ax) + right.format(bx=bx)

    bodies = joint(1)
    left_sites = ['A1'] + [f'D{i}' for i in range(1, joints + 1)]
    right_sites = ['B1'] + [f'E{i}' for i in range(1, joints + 1)]
    springs = []
    for i in range(1, joints + 1):
        for side, sites in (('L', left_sites), ('R', right_sites)):
            springs.append(
                f'<spatial name="spring{side}{i}" stiffness="{SPRING_N_PER_M}" '
                f'springlength="{SPRING_FREE_LENGTH_M}"><site site="{sites[i - 1]}"/>'
                f'<site site="{sites[i]}"/></spatial>')
    tendon = lambda name, sites: (f'<spatial name="{name}">'
                                  + ''.join(f'<site site="{x}"/>' for x in sites) + '</spatial>')
    return f"""<mujoco model="xneck_{joints}x">
  <option timestep="{STEP_S}" integrator="RK4" gravity="0 0 0"/>
  <default><equality solref="{2 * STEP_S} 1" solimp="0.9999 0.9999 0.001"/></default>
  <worldbody>
    <site name="A1" pos="{-BAR_M / 2} 0 0"/><site name="B1" pos="{BAR_M / 2} 0 0"/>
    {bodies}
  </worldbody>
  <equality>{''.join(equalities)}</equality>
  <tendon>{tendon('left', left_sites)}{tendon('right', right_sites)}{''.join(springs)}</tendon>
  <actuator>
    <motor name="fL" tendon="left" gear="-1" ctrllimited="false"/>
    <motor name="fR" tendon="right" gear="-1" ctrllimited="false"/>
  </actuator>
</mujoco>"""


def top_bar_angles(model, data, joints):
    """alpha_i: each top bar's rotation relative to the bar below it."""
    absolute = []
    for i in range(1, joints + 1):
        r = data.body(f'top{i}').xmat
        absolute.append(math.atan2(r[3], r[0]))
    return [a - (absolute[i - 1] if i else 0.0) for i, a in enumerate(absolute)]


def step_response(joints, duration_s, sample_s):
    model = mujoco.MjModel.from_xml_string(mjcf(joints))
    data = mujoco.MjData(model)
    data.ctrl[:] = TENSIONS_N
    per_sample = round(sample_s / STEP_S)
    samples = [(0.0, top_bar_angles(model, data, joints))]
    for k in range(1, round(duration_s / sample_s) + 1):
        mujoco.mj_step(model, data, nstep=per_sample)
        samples.append((k * sample_s, top_bar_angles(model, data, joints)))
    return samples


def xneck_step_response(xneck, joints, duration_s, workdir):
    params = os.path.join(workdir, 'shared.toml')
    with open(params, 'w') as f:
        f.write(SHARED_PARAMS)
    out = os.path.join(workdir, f'open-loop-{joints}')
    subprocess.run(xneck + ['simulate', 'open-loop', '--joints', str(joints), '--params', params,
                            '--from', '10,10', '--to', ','.join(map(str, TENSIONS_N)),
                            '--duration', str(duration_s), '--dt', str(STEP_S), '--out', out],
                   check=True, stdout=subprocess.DEVNULL)
    with open(os.path.join(out, 'trajectory.csv')) as f:
        rows = list(csv.DictReader(f))
    return [(float(r['time_s']), [float(r[f'alpha{i}_rad']) for i in range(1, joints + 1)])
            for r in rows]


def check(joints, duration_s, xneck, tolerance_deg, workdir):
    reference = xneck_step_response(xneck, joints, duration_s, workdir)
    sample_s = reference[1][0] - reference[0][0]
    peer = step_response(joints, duration_s, sample_s)
    worst = max(abs(math.degrees(a - b)) for (_, x), (_, y) in zip(reference, peer)
                for a, b in zip(x, y))
    final = [round(math.degrees(a), 4) for a in peer[-1][1]]
    ok = worst <= tolerance_deg
    print(f'n = {joints}: MuJoCo vs xneck over the {duration_s} s step: max |d alpha| = '
          f'{worst:.2e} deg (limit {tolerance_deg}) -> {"same physics" if ok else "DIFFERENT"}; '
          f'MuJoCo final alpha = {final} deg')
    return ok


def mujoco_step_us(joints, steps, repeats):
    """Best of `repeats` loops of `steps` RK4 steps, in C, during the step response."""
    model = mujoco.MjModel.from_xml_string(mjcf(joints))
    best = math.inf
    for _ in range(repeats):
        data = mujoco.MjData(model)
        data.ctrl[:] = TENSIONS_N
        start = time.perf_counter()
        mujoco.mj_step(model, data, nstep=steps)
        best = min(best, (time.perf_counter() - start) / steps)
    return best * 1e6


UNITS = {'ps': 1e-6, 'ns': 1e-3, 'µs': 1.0, 'us': 1.0, 'ms': 1e3, 's': 1e6}


def xneck_step_us(joints):
    """The median of criterion's `rk4_step_n{joints}` (plant/benches/plant.rs), in µs."""
    name = f'rk4_step_n{joints}'
    run = subprocess.run(['cargo', 'bench', '--quiet', '-p', 'xneck-plant', '--bench', 'plant', '--',
                          '--warm-up-time', '1', '--measurement-time', '3', f'^{name}$'],
                         check=True, capture_output=True, text=True)
    found = re.search(name + r'\s+time:\s+\[\S+ \S+ (\S+) (\S+) \S+ \S+\]', run.stdout)
    if not found:
        sys.exit(f'no "{name}" line in the bench output:\n{run.stdout}\n{run.stderr}')
    return float(found.group(1)) * UNITS[found.group(2)]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--joints', default='2,6', help='comma-separated joint counts (default 2,6)')
    parser.add_argument('--rounds', type=int, default=3, help='same-run timing pairs per n (default 3)')
    parser.add_argument('--steps', type=int, default=5000, help='MuJoCo steps per timed loop')
    parser.add_argument('--repeats', type=int, default=5, help='MuJoCo loops per round; best kept')
    parser.add_argument('--check-duration', type=float, default=0.3, help='step response length (s)')
    parser.add_argument('--tolerance-deg', type=float, default=0.1)
    parser.add_argument('--xneck', default=None,
                        help='the xneck binary (default: cargo run --quiet --)')
    parser.add_argument('--check-only', action='store_true', help='no timing')
    args = parser.parse_args()
    xneck = [args.xneck] if args.xneck else ['cargo', 'run', '--quiet', '--']
    joints = [int(n) for n in args.joints.split(',')]
    print(f'MuJoCo {mujoco.__version__}, RK4, dt = {STEP_S * 1e3} ms, tensions {TENSIONS_N} N')
    with tempfile.TemporaryDirectory() as workdir:
        same = all([check(n, args.check_duration, xneck, args.tolerance_deg, workdir) for n in joints])
    if not same:
        sys.exit('the two models disagree: no timing comparison')
    if args.check_only:
        return
    print(f'\n{"n":>2} {"round":>5} {"MuJoCo RK4 (µs)":>16} {"xneck RK4 (µs)":>15} {"ratio":>7}')
    for n in joints:
        ratios = []
        for k in range(1, args.rounds + 1):
            peer = mujoco_step_us(n, args.steps, args.repeats)
            ours = xneck_step_us(n)
            ratios.append(peer / ours)
            print(f'{n:>2} {k:>5} {peer:>16.2f} {ours:>15.3f} {peer / ours:>6.1f}x')
        print(f'{n:>2} {"all":>5} {"":>16} {"":>15} {min(ratios):.1f}-{max(ratios):.1f}x')


if __name__ == '__main__':
    main()
