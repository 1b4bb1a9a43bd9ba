"""The scene of zenarm's sim tick bench, and an independent reference for checking it.

Shared by pybullet_tick.py and mujoco_model.py. The numbers mirror zenarm's:
services/sim/benches/tick.rs (spheres, the moving target), services/model/src/lib.rs
(PANDA_READY), services/config/src/lib.rs (SimConfig defaults: 240 Hz, gravity, joint
damping 0.1, drive wn = 15 rad/s, zeta = 1).

The reference is plain numpy on the URDF (xml.etree, no simulator): forward kinematics
(URDF convention: child = parent * origin(xyz, rpy) * rot(axis, q)), the ten collision
capsules posed in the world (a capsule is the segment of `length` along the local z of
its <origin>, swept by `radius`, as zenarm's model reads it), and the signed distance of
a capsule to a sphere (segment-point distance minus both radii, negative inside).
"""

import math
import os
import xml.etree.ElementTree as ET

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
URDF = os.path.normpath(os.path.join(HERE, "..", "..", "assets", "panda", "panda.urdf"))
# zenarm's FK reference (the ready pose and 48 random ones; zenarm matches it to 1e-9).
FK_REFERENCE = os.path.normpath(
    os.path.join(HERE, "..", "..", "services", "model", "tests", "data", "panda_fk_reference.json")
)

RATE_HZ = 240.0
DT = 1.0 / RATE_HZ
GRAVITY = (0.0, 0.0, -9.81)
JOINT_DAMPING = 0.1  # N m s/rad, sim.joint_damping (the URDF's 0.003 is not used)
NATURAL_FREQUENCY = 15.0  # rad/s, sim.drive.natural_frequency_rad_s
DAMPING_RATIO = 1.0  # sim.drive.damping_ratio
PANDA_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
SPHERE_RADIUS = 0.08
SPHERES = ((0.5, 0.0, 0.5), (0.3, 0.3, 0.4), (0.2, -0.3, 0.7))
DISTANCE_MAX = 10.0  # m: every capsule-sphere pair is reported


def target(tick):
    """The tick bench's drive target: joint 1 swings 0.3 sin(t) rad, t = tick / 240 s."""
    q = list(PANDA_READY)
    q[0] = 0.3 * math.sin(tick / RATE_HZ)
    return q


def _floats(text, default="0 0 0"):
    return np.array([float(v) for v in (text or default).split()])


def rpy_matrix(rpy):
    """URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def axis_angle(axis, angle):
    """Rodrigues: rotation by `angle` about the unit vector `axis`."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def _origin(element):
    o = element.find("origin") if element is not None else None
    if o is None:
        return np.zeros(3), np.eye(3)
    return _floats(o.get("xyz")), rpy_matrix(_floats(o.get("rpy")))


class Urdf:
    """The chain, inertials and capsules of a serial URDF (the Panda's: one root, no branches)."""

    def __init__(self, path=URDF):
        root = ET.parse(path).getroot()
        self.links = {}  # name -> {"mass", "com", "inertia" (3x3, link frame), "capsules"}
        for link in root.findall("link"):
            entry = {"mass": 0.0, "com": np.zeros(3), "inertia": np.zeros((3, 3)), "capsules": []}
            inertial = link.find("inertial")
            if inertial is not None:
                xyz, rot = _origin(inertial)
                i = inertial.find("inertia").attrib
                tensor = np.array(
                    [
                        [float(i["ixx"]), float(i["ixy"]), float(i["ixz"])],
                        [float(i["ixy"]), float(i["iyy"]), float(i["iyz"])],
                        [float(i["ixz"]), float(i["iyz"]), float(i["izz"])],
                    ]
                )
                entry.update(
                    mass=float(inertial.find("mass").get("value")), com=xyz, inertia=rot @ tensor @ rot.T
                )
            for collision in link.findall("collision"):
                capsule = collision.find("geometry/capsule")
                if capsule is None:
                    raise ValueError(f"{link.get('name')}: only <capsule> collision geometry is expected")
                xyz, rot = _origin(collision)
                entry["capsules"].append(
                    {
                        "name": collision.get("name"),
                        "origin": (xyz, rot),
                        "radius": float(capsule.get("radius")),
                        "length": float(capsule.get("length")),
                    }
                )
            self.links[link.get("name")] = entry
        self.joints = []  # in chain order from the root
        by_parent = {}
        for joint in root.findall("joint"):
            limit = joint.find("limit")
            by_parent[joint.find("parent").get("link")] = {
                "name": joint.get("name"),
                "type": joint.get("type"),
                "child": joint.find("child").get("link"),
                "origin": _origin(joint),
                "axis": _floats(joint.find("axis").get("xyz") if joint.find("axis") is not None else None, "1 0 0"),
                "effort": float(limit.get("effort")) if limit is not None else 0.0,
                "velocity": float(limit.get("velocity")) if limit is not None else 0.0,
            }
        children = {j["child"] for j in by_parent.values()}
        (self.root,) = [name for name in self.links if name not in children]
        link = self.root
        while link in by_parent:
            self.joints.append(by_parent[link])
            link = by_parent[link]["child"]
        self.movable = [j for j in self.joints if j["type"] in ("revolute", "continuous", "prismatic")]

    def fk(self, q):
        """World pose (position, rotation) of every link frame, base fixed at the origin."""
        if len(q) != len(self.movable):
            raise ValueError(f"{len(q)} joint values for {len(self.movable)} movable joints")
        frames = {self.root: (np.zeros(3), np.eye(3))}
        values = iter(q)
        parent = self.root
        for joint in self.joints:
            p, r = frames[parent]
            xyz, rot = joint["origin"]
            p, r = p + r @ xyz, r @ rot
            if joint["type"] == "prismatic":
                p = p + r @ joint["axis"] * next(values)
            elif joint["type"] != "fixed":
                r = r @ axis_angle(joint["axis"], next(values))
            frames[joint["child"]] = (p, r)
            parent = joint["child"]
        return frames

    def capsules(self, q):
        """The capsules in the world at q, in link order: (name, end a, end b, radius)."""
        frames = self.fk(q)
        out = []
        for name, link in self.links.items():
            p, r = frames[name]
            for c in link["capsules"]:
                xyz, rot = c["origin"]
                centre, half = p + r @ xyz, r @ rot @ np.array([0.0, 0.0, c["length"] / 2])
                out.append((c["name"], centre - half, centre + half, c["radius"]))
        return out


def capsule_sphere_distance(a, b, radius, centre, sphere_radius):
    """Signed distance between the capsule (segment a-b, radius) and a sphere."""
    ab = b - a
    t = np.clip(np.dot(centre - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(centre - (a + t * ab)) - radius - sphere_radius)


def reference_distances(urdf, q, spheres):
    """distances[s][c]: sphere s to capsule c at q (the numpy reference)."""
    caps = urdf.capsules(q)
    return [
        [capsule_sphere_distance(a, b, r, np.asarray(s), SPHERE_RADIUS) for _, a, b, r in caps] for s in spheres
    ]
