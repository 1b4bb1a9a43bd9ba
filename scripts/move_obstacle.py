#!/usr/bin/env python3
"""Sweep an obstacle through a running zenarm sim from Python, like dragging a slider.

A plain Zenoh client: the `eclipse-zenoh` package (pinned in requirements.txt) and
`struct` packing of the wire format documented in messages/README.md. No zenarm code.

Typical usage (a sim listening on the default tcp/127.0.0.1:7447):

    python3 -m venv .venv && .venv/bin/pip install -r scripts/requirements.txt
    .venv/bin/python scripts/move_obstacle.py ball --sphere 0.05 \
        --from 0.6 -0.4 0.5 --to 0.6 0.4 0.5 --speed 0.1 --back-and-forth
"""

import argparse
import math
import struct
import sys
import time

import zenoh

PROTOCOL_VERSION = 5
KIND_OBSTACLE_UPDATE = 5
PRIMITIVE_SPHERE = 0
SHAPE_PRIMITIVE = 0
ACTION_SET = 0


def obstacle_update(position, radius=None):
    """The bytes of an ObstacleUpdate that sets the obstacle's pose (and sphere shape).

    Frame header: u16 version, u16 kind. Body: apply_at_tick = None (u8 0); action Set
    (u32 0): pose = position [3 x f64] + quaternion x y z w [4 x f64]; shape Option.
    """
    out = struct.pack("<HH", PROTOCOL_VERSION, KIND_OBSTACLE_UPDATE)
    out += struct.pack("<B", 0)  # apply_at_tick: None
    out += struct.pack("<I", ACTION_SET)
    out += struct.pack("<3d", *position)
    out += struct.pack("<4d", 0.0, 0.0, 0.0, 1.0)
    if radius is None:
        out += struct.pack("<B", 0)  # shape: None (keep the current one)
    else:
        out += struct.pack("<B", 1)  # shape: Some(Primitive(Sphere { radius_m }))
        out += struct.pack("<IId", SHAPE_PRIMITIVE, PRIMITIVE_SPHERE, radius)
    return out


def sweep_position(start, end, speed, t, back_and_forth):
    length = math.dist(start, end)
    duration = length / speed if speed > 0 else 0.0
    if duration <= 0:
        s = 1.0
    elif back_and_forth:
        phase = math.fmod(t / duration, 2.0)
        s = phase if phase <= 1.0 else 2.0 - phase
    else:
        s = min(t / duration, 1.0)
    return [a + (b - a) * s for a, b in zip(start, end)], duration


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("id", help="obstacle id ([A-Za-z0-9_.-])")
    parser.add_argument("--sphere", type=float, metavar="R", required=True, help="sphere radius, m")
    parser.add_argument("--from", dest="start", type=float, nargs=3, metavar=("X", "Y", "Z"), required=True)
    parser.add_argument("--to", dest="end", type=float, nargs=3, metavar=("X", "Y", "Z"), required=True)
    parser.add_argument("--speed", type=float, required=True, metavar="M_PER_S")
    parser.add_argument("--rate", type=float, default=60.0, metavar="HZ", help="poses per second")
    parser.add_argument("--back-and-forth", action="store_true")
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
    args = parser.parse_args()
    if not (args.sphere > 0 and args.speed > 0 and 0 < args.rate <= 10000):
        parser.error("--sphere, --speed and --rate must be positive (rate at most 10 kHz)")
    if not all(math.isfinite(v) for v in args.start + args.end):
        parser.error("--from and --to must be finite")

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", f'["{args.connect}"]')
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    key = f"zenarm/{args.robot}/obstacles/{args.id}"
    publisher = session.declare_publisher(key)
    # Never sleep a fixed time: wait until the sim's subscriber is matched.
    deadline = time.monotonic() + 5.0
    while not publisher.matching_status.matching:
        if time.monotonic() > deadline:
            print(f"error: no sim subscribes to {key}", file=sys.stderr)
            session.close()
            return 1
        time.sleep(0.005)

    period = 1.0 / args.rate
    start = time.monotonic()
    k = 0
    published = 0
    try:
        while True:
            due = start + k * period
            time.sleep(max(0.0, due - time.monotonic()))
            t = k * period
            position, duration = sweep_position(args.start, args.end, args.speed, t, args.back_and_forth)
            publisher.put(obstacle_update(position, args.sphere if k == 0 else None))
            published += 1
            if not args.back_and_forth and t >= duration:
                break
            k += 1
    except KeyboardInterrupt:
        pass
    print(f"published {published} poses on {key}")
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
