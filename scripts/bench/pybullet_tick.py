#!/usr/bin/env python3
"""Time one tick of zenarm's sim tick-bench scene in PyBullet 3.2.7, from Python.

One tick = what the issue asks of PyBullet: the position motors set to the moving target
(setJointMotorControlArray, POSITION_CONTROL, force capped at the URDF effort limits),
one stepSimulation (1/240 s), then getClosestPoints(arm, sphere, distance=10) for each
sphere (one result per arm capsule: 10 per sphere). Python's call overhead is part of the
figure, as it is of any PyBullet loop. Prints us per tick and ticks/s: the median of the
repeats and every repeat; then sanity checks (tracking error, distances against an
independent numpy computation at PyBullet's own joint state).

Typical usage (from the repository root):

    python3 -m venv /tmp/benchvenv && /tmp/benchvenv/bin/pip install -r scripts/bench/requirements.txt
    /tmp/benchvenv/bin/python scripts/bench/pybullet_tick.py --spheres 3 --seconds 2 --repeats 5
"""

import argparse
import importlib.metadata
import json
import sys
import time

import numpy as np
import pybullet as p

import panda_scene as scene


def build(spheres):
    """The arm at the ready pose, the spheres, gravity and the time step; returns ids."""
    p.connect(p.DIRECT)
    # Without URDF_USE_INERTIA_FROM_FILE PyBullet recomputes every inertia from the
    # collision shapes: the URDF's inertials are the ones zenarm uses.
    arm = p.loadURDF(scene.URDF, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE)
    urdf = scene.Urdf()
    joints, efforts = [], []
    for j in range(p.getNumJoints(arm)):
        info = p.getJointInfo(arm, j)
        link = info[12].decode()
        if urdf.links[link]["mass"] == 0.0:
            # A link without <inertial> (panda_link8, the flange) gets 1 kg and a 1 kg m^2
            # inertia from PyBullet; zenarm merges it, massless, into its parent.
            p.changeDynamics(arm, j, mass=0.0, localInertiaDiagonal=[0.0, 0.0, 0.0])
        if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
            joints.append(j)
            efforts.append(info[10])
            # zenarm's viscous joint damping (the URDF's 0.003 is replaced, as in zenarm).
            p.changeDynamics(arm, j, jointDamping=scene.JOINT_DAMPING)
    if len(joints) != len(scene.PANDA_READY):
        sys.exit(f"expected {len(scene.PANDA_READY)} movable joints, the URDF has {len(joints)}")
    # PyBullet damps multibody links by 0.04 by default; rapier's bodies are undamped.
    p.changeDynamics(arm, -1, linearDamping=0.0, angularDamping=0.0)
    for j, q in zip(joints, scene.PANDA_READY):
        p.resetJointState(arm, j, q)
    p.setTimeStep(scene.DT)
    p.setGravity(*scene.GRAVITY)
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=scene.SPHERE_RADIUS)
    bodies = [p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, basePosition=c) for c in spheres]
    return arm, joints, efforts, bodies


def run(args):
    spheres = scene.SPHERES[: args.spheres]
    arm, joints, efforts, bodies = build(spheres)
    tick = 0
    # Local names: the loop is Python, as the study's was; keep its own overhead small.
    set_motors, step, closest = p.setJointMotorControlArray, p.stepSimulation, p.getClosestPoints
    mode, target, dmax = p.POSITION_CONTROL, scene.target, scene.DISTANCE_MAX
    read_state = p.getJointStates if args.with_state else None

    def ticks(n):
        nonlocal tick
        results = None
        for _ in range(n):
            set_motors(arm, joints, mode, targetPositions=target(tick), forces=efforts)
            step()
            tick += 1
            results = [closest(arm, b, dmax) for b in bodies]
            if read_state:
                read_state(arm, joints)
        return results

    def timed(seconds, count):
        """us per tick over `count` ticks, or over batches of 240 for `seconds`."""
        done, start = 0, time.perf_counter()
        while True:
            n = count or 240
            ticks(n)
            done += n
            elapsed = time.perf_counter() - start
            if count or elapsed >= seconds:
                return elapsed / done * 1e6, done

    timed(args.warmup, 0)
    repeats, errors, hold = [], [], 0.0
    for _ in range(args.repeats):
        us, _ = timed(args.seconds, args.ticks)
        repeats.append(us)
        q = [s[0] for s in p.getJointStates(arm, joints)]
        errors.append(max(abs(a - b) for a, b in zip(q, target(tick - 1))))
        hold = max([hold] + [abs(a - b) for a, b in zip(q[1:], scene.PANDA_READY[1:])])
    # Sanity: distances from one more tick against numpy at PyBullet's own state.
    results = ticks(1)
    q = [s[0] for s in p.getJointStates(arm, joints)]
    reference = scene.reference_distances(scene.Urdf(), q, spheres)
    counts = [len(r) for r in results]
    got = [sorted(pt[8] for pt in r) for r in results]
    check = max(abs(a - b) for g, r in zip(got, reference) for a, b in zip(g, sorted(r)))
    median = float(np.median(repeats))
    return {
        "engine": "pybullet",
        "version": f"PyBullet {importlib.metadata.version('pybullet')}",
        "spheres": len(spheres),
        "tick_us_median": median,
        "ticks_per_s": 1e6 / median,
        "tick_us_repeats": repeats,
        "max_q_error_rad_end_of_repeats": errors,
        "hold_error_rad_joints_2_7": hold,
        "closest_points_per_sphere": counts,
        "min_distance_m": min(min(g) for g in got),
        "distance_vs_numpy_max_abs_m": check,
        "ticks_total": tick,
        "with_state": bool(args.with_state),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--spheres", type=int, choices=(1, 3), default=1)
    parser.add_argument("--seconds", type=float, default=2.0, help="wall time per repeat, s (default 2)")
    parser.add_argument("--ticks", type=int, default=0, help="ticks per repeat instead of --seconds")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=float, default=1.0, help="warm-up, s (default 1)")
    parser.add_argument("--with-state", action="store_true", help="also getJointStates every tick")
    # A file, not stdout: PyBullet's C code prints warnings to stdout without newlines.
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    args = parser.parse_args()
    out = run(args)
    # 1e-5 m: far below any modelling error, with room for a single-precision build.
    distances_ok = out["closest_points_per_sphere"] == [10] * out["spheres"] and out["distance_vs_numpy_max_abs_m"] < 1e-5
    tracking_ok = max(out["max_q_error_rad_end_of_repeats"]) < 0.1 and out["hold_error_rad_joints_2_7"] < 5e-3
    if not (distances_ok and tracking_ok):
        print(json.dumps(out), file=sys.stderr)
        sys.exit("sanity check failed: the closest points do not match the URDF's capsules, or the arm left its target")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    print(f"\n{out['version']}, {out['spheres']} sphere(s), {out['ticks_total']} ticks in all")
    print(f"tick: {out['tick_us_median']:.2f} us median ({out['ticks_per_s']:,.0f} ticks/s)")
    print("repeats, us: " + ", ".join(f"{us:.2f}" for us in out["tick_us_repeats"]))
    print("max |q - target| at the end of each repeat, rad: " + ", ".join(f"{e:.2e}" for e in out["max_q_error_rad_end_of_repeats"]))
    print(f"joints 2-7 vs the ready pose: {out['hold_error_rad_joints_2_7']:.1e} rad")
    print(f"closest points per sphere: {out['closest_points_per_sphere']}, min distance "
          f"{out['min_distance_m']:.4f} m, |PyBullet - numpy| <= {out['distance_vs_numpy_max_abs_m']:.1e} m")


if __name__ == "__main__":
    main()
