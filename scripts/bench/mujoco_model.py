#!/usr/bin/env python3
"""Build the MuJoCo model of zenarm's sim tick-bench scene from our URDF, check it, write MJCF.

MuJoCo compiles the URDF itself (mujoco.MjSpec.from_file); this script then sets what
zenarm sets and the URDF does not hold, adds the spheres, and checks the compiled model:

- URDF import as MuJoCo does it: the fixed root (panda_link0) is fused into the world
  body, links behind fixed joints (panda_link8) into their parent, as zenarm merges them;
  a site named after each fused link keeps its frame. The <capsule radius length>
  elements come through as capsule geoms (size = radius, length / 2; axis = local z).
- zenarm's settings: 1/240 s, gravity (0, 0, -9.81), viscous joint damping 0.1 N m s/rad.
  The URDF's <dynamics damping="0.003" friction="0.2"> is replaced: zenarm ignores both,
  and MuJoCo would turn the friction into a dry-friction constraint row per joint.
- No actuators: the harness applies zenarm's drive torques as qfrc_applied. The drive's
  inputs ride in the model: the ready pose as keyframe "ready", the torque caps as the
  joints' actuatorfrcrange (the URDF effort limits, imported by MuJoCo), the URDF velocity
  limits (which MuJoCo does not import) and wn, zeta as numerics.
- Collisions: arm geoms contype 1 / conaffinity 0, spheres contype 0 / conaffinity 1, so
  only arm-sphere pairs are ever tested (zenarm's collision groups do the same).
- The spheres: radius 0.08 m, geoms of the world body (static; zenarm's are kinematic
  bodies that never move in the bench).

Checks (on the model reloaded from the written XML, which is what the C harness runs):
capsule count, names and sizes; body masses, centres of mass and inertia tensors against
the URDF; forward kinematics of all 50 configurations of zenarm's FK reference
(services/model/tests/data/panda_fk_reference.json, which zenarm matches to 1e-9) and the
capsules' world segments against an independent numpy FK; mj_geomDistance against numpy;
the harness's gravity term (-m J_com^T g, one subtree-COM Jacobian) against MuJoCo's own
qfrc_bias at zero velocity. MuJoCo's XML writer keeps 6 significant digits, so the
written model differs from the URDF by up to ~1e-6 (relative): the tolerances say so.

Typical usage (from the repository root):

    /tmp/benchvenv/bin/python scripts/bench/mujoco_model.py --spheres 3 /tmp/panda_3.xml
"""

import argparse
import json
import os
import sys

import mujoco
import numpy as np

import panda_scene as scene

TOL_XML = 1e-5  # m, rad, relative: the XML's 6 significant digits, with room to spare
TOL_MJB = 1e-9  # the binary model holds the compiled doubles: only FK round-off is left


def build(urdf, spheres):
    """The MjSpec of the scene, from the URDF file."""
    spec = mujoco.MjSpec.from_file(scene.URDF)
    spec.modelname = f"zenarm_panda_{len(spheres)}_spheres"
    spec.option.timestep = scene.DT
    spec.option.gravity = scene.GRAVITY
    # Euler (MuJoCo's default; semi-implicit, joint damping integrated implicitly): the
    # closest to rapier's symplectic Euler with implicit joint damping.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    for joint in spec.joints:
        # MuJoCo 4's damping is a polynomial in the joint speed: keep the linear term only.
        joint.damping = [scene.JOINT_DAMPING, 0.0, 0.0]
        joint.frictionloss = 0.0
        joint.armature = 0.0
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = 1, 0
    # A site in each link that compiling fuses into its parent (no joint below it).
    moving = {j["child"] for j in urdf.movable}
    for body in spec.bodies:
        if body.name in urdf.links and body.name not in moving and body.name != urdf.root:
            body.add_site(name=body.name)
    for i, centre in enumerate(spheres):
        spec.worldbody.add_geom(
            name=f"sphere{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[scene.SPHERE_RADIUS, 0, 0],
            pos=centre,
            contype=0,
            conaffinity=1,
        )
    spec.add_key(name="ready", qpos=list(scene.PANDA_READY))
    spec.add_numeric(name="zenarm_velocity_limit", data=[j["velocity"] for j in urdf.movable])
    spec.add_numeric(name="zenarm_drive_wn_zeta", data=[scene.NATURAL_FREQUENCY, scene.DAMPING_RATIO])
    return spec


class Checks:
    """Collects named checks with their worst error and tolerance; fails at the end."""

    def __init__(self):
        self.rows = []

    def close(self, name, error, tol):
        self.rows.append((name, float(error), tol))

    def true(self, name, ok):
        self.rows.append((name, 0.0 if ok else 1.0, 0.5))

    def report(self):
        for name, error, tol in self.rows:
            print(f"  {'ok  ' if error <= tol else 'FAIL'} {name}: {error:.2e} (tolerance {tol:.0e})")
        return all(error <= tol for _, error, tol in self.rows)


def quat_matrix(q_xyzw):
    x, y, z, w = q_xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def verify(m, urdf, spheres, tol):
    d = mujoco.MjData(m)
    c = Checks()
    name = lambda kind, i: mujoco.mj_id2name(m, kind, i)  # noqa: E731
    caps = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    urdf_caps = [(n, cap) for n, link in urdf.links.items() for cap in link["capsules"]]
    c.true(f"{len(caps)} capsule geoms, named as the URDF's {len(urdf_caps)} in link order",
           [name(mujoco.mjtObj.mjOBJ_GEOM, g) for g in caps] == [cap["name"] for _, cap in urdf_caps])
    c.true(f"{m.ngeom - len(caps)} sphere geoms, {m.nv} dofs, no actuator",
           m.ngeom - len(caps) == len(spheres) and m.nv == len(urdf.movable) and m.nu == 0)
    c.close("capsule radius and half-length vs URDF, m",
            max(abs(m.geom_size[g][0] - cap["radius"]) + abs(m.geom_size[g][1] - cap["length"] / 2)
                for g, (_, cap) in zip(caps, urdf_caps)), 1e-9)
    # Only arm-sphere pairs pass MuJoCo's contype/conaffinity filter.
    passes = lambda a, b: (m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a])  # noqa: E731
    pairs = {(a, b) for a in range(m.ngeom) for b in range(a + 1, m.ngeom) if passes(a, b)}
    c.true("collision filter admits exactly the capsule-sphere pairs",
           pairs == {tuple(sorted((a, b))) for a in caps for b in range(m.ngeom) if b not in caps})
    c.close("joint damping (linear, higher orders), frictionloss, armature vs 0.1, 0, 0, 0",
            np.abs(m.dof_damping - scene.JOINT_DAMPING).max() + np.abs(m.dof_dampingpoly).max()
            + np.abs(m.dof_frictionloss).max() + np.abs(m.dof_armature).max(), 0.0)
    c.close("torque caps (actuatorfrcrange) vs URDF effort, N m",
            max(abs(m.jnt_actfrcrange[k][1] - j["effort"]) + abs(m.jnt_actfrcrange[k][0] + j["effort"])
                for k, j in enumerate(urdf.movable)), 0.0)
    c.close("timestep vs 1/240 s, relative", abs(m.opt.timestep - scene.DT) / scene.DT, tol)
    c.close("keyframe 'ready' vs PANDA_READY, rad", np.abs(m.key_qpos[0] - scene.PANDA_READY).max(), tol)
    c.true("Euler integrator, implicit joint damping, no sleeping",
           m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
           and not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
           and not m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP)
    # Mass properties: every moving body is one URDF link (the fused ones are massless).
    mass_err = com_err = inertia_err = 0.0
    for b in range(1, m.nbody):
        link = urdf.links[name(mujoco.mjtObj.mjOBJ_BODY, b)]
        mass_err = max(mass_err, abs(m.body_mass[b] - link["mass"]))
        com_err = max(com_err, np.abs(m.body_ipos[b] - link["com"]).max())
        w, x, y, z = m.body_iquat[b]
        r = quat_matrix([x, y, z, w])
        tensor = r @ np.diag(m.body_inertia[b]) @ r.T
        inertia_err = max(inertia_err, np.abs(tensor - link["inertia"]).max() / np.abs(link["inertia"]).max())
    moving_mass = sum(urdf.links[j["child"]]["mass"] for j in urdf.movable)
    c.close(f"body masses vs URDF (moving {m.body_subtreemass[1]:.5f} kg of {moving_mass:.5f}), kg", mass_err, 1e-12)
    c.close("centres of mass vs URDF, m", com_err, tol)
    c.close("inertia tensors vs URDF, relative", inertia_err, tol)
    # Forward kinematics against zenarm's reference, and the capsules against numpy.
    with open(scene.FK_REFERENCE) as f:
        reference = json.load(f)["configs"]
    pos_err = rot_err = seg_err = 0.0
    for config in reference:
        d.qpos[:] = config["q"]
        mujoco.mj_kinematics(m, d)
        for link, pose in config["links_fp64"].items():
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
            if b >= 0:
                p, r = d.xpos[b], d.xmat[b].reshape(3, 3)
            else:
                s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, link)
                p, r = d.site_xpos[s], d.site_xmat[s].reshape(3, 3)
            pos_err = max(pos_err, np.abs(p - pose["pos"]).max())
            rot_err = max(rot_err, np.abs(r - quat_matrix(pose["quat_xyzw"])).max())
        for g, (_, a, e, _) in zip(caps, urdf.capsules(config["q"])):
            half = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g][1]
            ends = (d.geom_xpos[g] - half, d.geom_xpos[g] + half)
            seg_err = max(seg_err, np.abs(ends[0] - a).max(), np.abs(ends[1] - e).max())
    c.close(f"link and flange positions vs zenarm's FK reference ({len(reference)} poses), m", pos_err, tol)
    c.close("link and flange rotations vs zenarm's FK reference", rot_err, tol)
    c.close("capsule world segments vs numpy FK, m", seg_err, tol)
    # Distances and the gravity term at the ready pose (the harness's start).
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "ready"))
    mujoco.mj_forward(m, d)
    got = [[mujoco.mj_geomDistance(m, d, g, s, scene.DISTANCE_MAX, None) for g in caps]
           for s in range(m.ngeom) if s not in caps]
    want = scene.reference_distances(urdf, scene.PANDA_READY, spheres)
    c.close("mj_geomDistance vs numpy at the ready pose, m", np.abs(np.array(got) - np.array(want)).max(), tol)
    c.true(f"no contact at the ready pose (closest {np.min(got):.4f} m)", d.ncon == 0 and np.min(got) > 0)
    jac = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, d, jac, 1)
    gravity = -m.body_subtreemass[1] * jac.T @ m.opt.gravity
    c.close("gravity torque -m J_com^T g vs qfrc_bias at rest, N m", np.abs(gravity - d.qfrc_bias).max(), 1e-9)
    return c.report()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--spheres", type=int, choices=(1, 3), default=1)
    parser.add_argument("output", help="path of the MJCF XML to write")
    args = parser.parse_args()
    urdf = scene.Urdf()
    spheres = scene.SPHERES[: args.spheres]
    spec = build(urdf, spheres)
    compiled = spec.compile()
    with open(args.output, "w") as f:
        f.write(spec.to_xml())
    binary = os.path.splitext(args.output)[0] + ".mjb"
    mujoco.mj_saveModel(compiled, binary, None)
    ok = True
    for path, m, tol in (
        (args.output, mujoco.MjModel.from_xml_path(args.output), TOL_XML),
        (binary, mujoco.MjModel.from_binary_path(binary), TOL_MJB),
    ):
        print(f"MuJoCo {mujoco.mj_versionString()}: {path}, {m.nbody} bodies, {m.nv} dofs, "
              f"{m.ngeom} geoms ({args.spheres} sphere(s))")
        ok = verify(m, urdf, spheres, tol) and ok
    if not ok:
        sys.exit("the model does not match the URDF or zenarm's scene")


if __name__ == "__main__":
    main()
