#!/usr/bin/env python3
"""Pause, resume, step or reset a running zenarm sim from Python, or choose the command
source it follows: the same requests as `zenarm sim ...`, on the sim's `sim/control`
queryable.

A plain Zenoh client: the `eclipse-zenoh` package (pinned in requirements.txt) and
`struct` packing of the wire format documented in messages/README.md (ControlRequest,
kind 6; ControlReply, kind 7). No zenarm code.

Prints the sim's tick after the request (`tick N`) and exits 0; exits 1 with the sim's
reason when it refuses (a step while it runs, a reset with the wrong joint count) or when
no sim answers, and 2 for a request that can never be valid.

    .venv/bin/python scripts/sim_control.py pause
    .venv/bin/python scripts/sim_control.py step 10
    .venv/bin/python scripts/sim_control.py reset 0 -0.785 0 -2.356 0 1.571 0.785
    .venv/bin/python scripts/sim_control.py source optimizer --connect tcp/HOST:7447
"""

import argparse
import math
import re
import struct
import sys
import time

import zenoh

PROTOCOL_VERSION = 5
KIND_CONTROL_REQUEST = 6
KIND_CONTROL_REPLY = 7
# ControlRequest variants (messages/README.md, "6 ControlRequest").
RESET, PAUSE, RESUME, STEP, SELECT_SOURCE = 0, 1, 2, 3, 4
# ControlReply variants.
REPLY_DONE, REPLY_SNAPSHOT, REPLY_REFUSED = 0, 1, 2
ID = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def text(value):
    data = value.encode("utf-8")
    return struct.pack("<Q", len(data)) + data


def control_request(command, args):
    """The bytes of the ControlRequest for `command` (frame header, then the body)."""
    out = struct.pack("<HH", PROTOCOL_VERSION, KIND_CONTROL_REQUEST)
    if command == "pause":
        return out + struct.pack("<I", PAUSE)
    if command == "resume":
        return out + struct.pack("<I", RESUME)
    if command == "step":
        return out + struct.pack("<II", STEP, args.ticks)
    if command == "reset":
        if not args.q:
            return out + struct.pack("<IB", RESET, 0)  # q: None, the configured start
        return out + struct.pack("<IBQ", RESET, 1, len(args.q)) + struct.pack(
            "<%dd" % len(args.q), *args.q
        )
    return out + struct.pack("<I", SELECT_SOURCE) + text(args.source)


def parse_reply(payload):
    """(tick, None) for Done, (None, reason) for Refused or anything else."""
    if len(payload) < 8:
        return None, "a reply of %d bytes" % len(payload)
    version, kind, variant = struct.unpack_from("<HHI", payload, 0)
    if version != PROTOCOL_VERSION or kind != KIND_CONTROL_REPLY:
        return None, "a reply of version %d, kind %d" % (version, kind)
    if variant == REPLY_DONE and len(payload) == 16:
        return struct.unpack_from("<Q", payload, 8)[0], None
    if variant == REPLY_REFUSED and len(payload) >= 16:
        (length,) = struct.unpack_from("<Q", payload, 8)
        detail = payload[16 : 16 + length].decode("utf-8", errors="replace")
        return None, "the sim refused: " + detail
    return None, "an unexpected reply (variant %d)" % variant


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="Zenoh endpoint")
    parser.add_argument("--robot", default="panda", help="robot name in the keys")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait")
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("pause", help="stop advancing time")
    commands.add_parser("resume", help="advance time again")
    step = commands.add_parser("step", help="while paused, advance TICKS ticks")
    step.add_argument("ticks", type=int, nargs="?", default=1)
    reset = commands.add_parser("reset", help="tick 0, the arm at rest at Q (or the start)")
    reset.add_argument("q", type=float, nargs="*")
    source = commands.add_parser("source", help="follow cmd/SOURCE")
    source.add_argument("source")
    args = parser.parse_args()

    if args.command == "step" and not 1 <= args.ticks <= 2**32 - 1:
        parser.error("ticks must be 1 to 4294967295, got %d" % args.ticks)
    if args.command == "reset" and not all(math.isfinite(v) for v in args.q):
        parser.error("every joint value must be finite")
    if args.command == "source" and not ID.match(args.source):
        parser.error("source %r is not an id ([A-Za-z0-9_.-], 1 to 64 bytes)" % args.source)
    if not ID.match(args.robot):
        parser.error("robot %r is not an id" % args.robot)
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        parser.error("--timeout must be a positive number of seconds")

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", '["%s"]' % args.connect)
    config.insert_json5("scouting/multicast/enabled", "false")
    key = "zenarm/%s/sim/control" % args.robot
    try:
        session = zenoh.open(config)
    except zenoh.ZError as e:
        print("error: cannot reach %s: %s" % (args.connect, e), file=sys.stderr)
        return 1
    started = time.monotonic()
    with session:
        replies = session.get(
            key, payload=control_request(args.command, args), timeout=args.timeout
        )
        for reply in replies:
            if reply.ok is None:
                print("error: %s answered with an error" % key, file=sys.stderr)
                return 1
            tick, reason = parse_reply(bytes(reply.ok.payload.to_bytes()))
            if reason is not None:
                print("error: " + reason, file=sys.stderr)
                return 1
            print("tick %d" % tick)
            return 0
    # Zenoh ends a query at once when nothing reachable serves the key.
    if time.monotonic() - started >= args.timeout:
        when = " within %g s" % args.timeout
    else:
        when = " (nothing reachable serves it)"
    print(
        "error: no sim answered %s%s: is a sim for robot %r running and reachable?"
        % (key, when, args.robot),
        file=sys.stderr,
    )
    return 1


if __name__ == "__main__":
    sys.exit(main())
