#!/usr/bin/env bash
# zenarm's sim tick against PyBullet's and MuJoCo's on the same scene, in one sitting, and
# one table of the three (scripts/bench/README.md says what is measured and how the scenes
# differ).
#
# Typical usage (the checkout defaults to the one holding this script):
#
#     scripts/bench/compare_tick.sh [ZENARM_CHECKOUT]
#
# Environment:
#   BENCH_VENV     the Python venv; created from requirements.txt when missing
#                  (default ~/.cache/zenarm-bench-venv)
#   BENCH_SECONDS  wall time per repeat of the PyBullet and MuJoCo runs, s (default 2)
#   BENCH_REPEATS  repeats (default 5; the figure is their median)
#   CRITERION_LOG  a saved output of the cargo bench command below: parsed instead of
#                  running cargo (e.g. while someone else builds on the machine)
#   CARGO_TARGET_DIR, as for any cargo command (.ci/run uses ~/.cache/zenarm-target)
#
# Runs nothing in parallel: one build, then each measurement alone.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
checkout="$(cd "${1:-$here/../..}" && pwd)"
venv="${BENCH_VENV:-$HOME/.cache/zenarm-bench-venv}"
seconds="${BENCH_SECONDS:-2}"
repeats="${BENCH_REPEATS:-5}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

if [ ! -x "$venv/bin/python" ]; then
    echo "==> creating $venv from $here/requirements.txt"
    python3 -m venv "$venv"
    "$venv/bin/pip" install -r "$here/requirements.txt"
fi
py="$venv/bin/python"

echo "==> MuJoCo: the models from the URDF (checked), the C harness"
for n in 1 3; do
    "$py" "$here/mujoco_model.py" --spheres "$n" "$work/panda_$n.xml"
done
# The harness links the libmujoco the wheel ships, found through an rpath.
mj="$("$py" -c 'import mujoco, os; print(os.path.dirname(mujoco.__file__))')"
gcc -O2 -Wall -o "$work/mujoco_tick" "$here/mujoco_tick.c" -I"$mj/include" -L"$mj" \
    -l:libmujoco.so.4.0.1 -Wl,-rpath,"$mj" -lm

# criterion takes one filter, a regex.
bench=(cargo bench -p zenarm-sim --bench tick)
filter='tick_physics_plus_distances_[13]_obstacle(_every_tick_full_iterations)?$'
if [ -n "${CRITERION_LOG:-}" ]; then
    echo "==> zenarm: parsing $CRITERION_LOG"
    cp "$CRITERION_LOG" "$work/criterion.log"
else
    echo "==> zenarm: build, then ${bench[*]} -- '$filter'"
    (cd "$checkout" && "${bench[@]}" --no-run)
    (cd "$checkout" && "${bench[@]}" -- --color never "$filter") | tee "$work/criterion.log"
fi

for n in 1 3; do
    echo "==> PyBullet, $n sphere(s)"
    # (PyBullet's own loader prints a warning for panda_link8, which has no <inertial>.)
    "$py" "$here/pybullet_tick.py" --spheres "$n" --seconds "$seconds" --repeats "$repeats" \
        --json "$work/pybullet_$n.json"
    echo "==> MuJoCo, $n sphere(s)"
    "$work/mujoco_tick" "$work/panda_$n.mjb" --seconds "$seconds" --repeats "$repeats" \
        --json "$work/mujoco_$n.json"
done

"$py" - "$work" <<'EOF'
"""One table: us per tick, ticks/s, and zenarm's time over each engine's."""
import json, re, sys

work = sys.argv[1]
units = {"ps": 1e-6, "ns": 1e-3, "µs": 1.0, "us": 1.0, "ms": 1e3, "s": 1e6}
time_line = re.compile(r"time:\s+\[([\d.]+) (\S+) ([\d.]+) (\S+) ([\d.]+) (\S+)\]")
zenarm, baseline, name = {}, {}, None
for line in open(f"{work}/criterion.log", encoding="utf-8", errors="replace"):
    words = line.split()
    if words and words[0].startswith("tick_physics_plus_distances_"):
        name = words[0]  # the name is on its own line when longer than 23 characters
    m = time_line.search(line)
    if m and name:
        low, mid, high = (float(m.group(i)) * units[m.group(i + 1)] for i in (1, 3, 5))
        found = re.match(r"tick_physics_plus_distances_(\d+)_obstacle(_every_tick_full_iterations)?$", name)
        (baseline if found.group(2) else zenarm)[int(found.group(1))] = (mid, low, high)
        name = None
if sorted(zenarm) != [1, 3] or sorted(baseline) != [1, 3]:
    sys.exit(f"criterion log: found {sorted(zenarm)} and {sorted(baseline)} (full iterations) "
             "of the 1- and 3-obstacle ticks")
runs = {(e, n): json.load(open(f"{work}/{e}_{n}.json")) for e in ("pybullet", "mujoco") for n in (1, 3)}

print("\n| engine (one tick: drive, 1/240 s step, 10 capsule distances per sphere) "
      "| 1 sphere, us | ticks/s | 3 spheres, us | ticks/s |")
print("|---|---|---|---|---|")
row = lambda label, us: print(f"| {label} | " + " | ".join(f"{us[n]:.2f} | {1e6 / us[n]:,.0f}" for n in (1, 3)) + " |")
row("zenarm (rapier; criterion typical)", {n: zenarm[n][0] for n in (1, 3)})
row("zenarm, every tick at the full solver iterations (before issue 17)", {n: baseline[n][0] for n in (1, 3)})
row(runs["pybullet", 1]["version"] + " (Python; median of repeats)", {n: runs["pybullet", n]["tick_us_median"] for n in (1, 3)})
row(runs["mujoco", 1]["version"] + " (median of repeats)", {n: runs["mujoco", n]["tick_us_median"] for n in (1, 3)})
for e in ("pybullet", "mujoco"):
    ratio = {n: zenarm[n][0] / runs[e, n]["tick_us_median"] for n in (1, 3)}
    print(f"| zenarm / {e} (time per tick) | {ratio[1]:.2f}x | | {ratio[3]:.2f}x | |")
print()
for n in (1, 3):
    z, mj, pb = zenarm[n], runs["mujoco", n], runs["pybullet", n]
    print(f"{n} sphere(s): zenarm [{z[1]:.2f} {z[0]:.2f} {z[2]:.2f}] us; PyBullet repeats "
          + " ".join(f"{u:.2f}" for u in pb["tick_us_repeats"]) + "; MuJoCo repeats "
          + " ".join(f"{u:.2f}" for u in mj["tick_us_repeats"])
          + f"; MuJoCo without distances {mj['tick_without_distances_us_median']:.2f}, "
          f"bare mj_step {mj['mj_step_us_median']:.2f}")
print("The issue's target: zenarm / mujoco <= 3.")
EOF
