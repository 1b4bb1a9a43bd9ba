#!/usr/bin/env python3
"""Every shipped scenario under every strategy: run them, compare two runs, tabulate one.

A behaviour-preserving change keeps every scenario metric bit-identical except the
timings (wall-clock figures that differ from run to run). This script is how we show it:

    # before the change (a build of the old commit) and after it (the new build)
    python3 scripts/scenario_metrics.py run --zenarm /tmp/zenarm-old --out /tmp/before
    python3 scripts/scenario_metrics.py run --zenarm target/release/zenarm --out /tmp/after
    python3 scripts/scenario_metrics.py compare /tmp/before /tmp/after

`run` writes `<scenario>.<strategy>.json` per pair (the `--json` output of
`zenarm scenario run`, lockstep); `compare` exits 1 and names every metric that differs,
comparing the numbers' JSON text (serde_json prints the shortest text that reads back as
the same f64, so equal text is equal bits). `table DIR` prints one markdown table per
scenario, a column per strategy (BENCHMARKS.md's side-by-side tables). Only the standard
library is needed.
"""

import argparse
import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
STRATEGIES = ["script", "seed", "qp", "sqp", "mpc", "hybrid"]
# Wall-clock figures: they differ between any two runs and are not compared.
TIMINGS = {
    "controller_tick_us_p50",
    "controller_tick_us_p99",
    "controller_tick_us_max",
    "sim_tick_us_p50",
    "sim_tick_us_p99",
    "sim_tick_us_max",
    "planner_compute_us_p50",
    "planner_compute_us_p99",
    "plan_solve_s",
    "wall_time_s",
    "realtime_factor",
}


def scenarios():
    return sorted((ROOT / "config" / "scenarios").glob("*.toml"))


def run(args):
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    failed = 0
    for scenario in scenarios():
        if args.scenarios and scenario.stem not in args.scenarios:
            continue
        for strategy in args.strategies or STRATEGIES:
            target = out / f"{scenario.stem}.{strategy}.json"
            cmd = [args.zenarm, "scenario", "run", str(scenario), "--strategy", strategy,
                   "--json", str(target)]
            done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  text=True)
            if done.returncode != 0:
                failed += 1
                print(f"FAILED {scenario.stem} {strategy}: {done.stderr.strip()}")
            else:
                print(f"ran {scenario.stem} {strategy}")
    return 1 if failed else 0


def load(path):
    # Numbers kept as their JSON text: equal text is the same f64.
    return json.loads(path.read_text(), parse_float=str, parse_int=str)


def short(value):
    """A metric for a table: numbers to 4 significant digits."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return str(int(number)) if str(value).isdigit() else f"{number:.4g}"


def compare(args):
    a, b = pathlib.Path(args.before), pathlib.Path(args.after)
    names = sorted({p.name for p in a.glob("*.json")} | {p.name for p in b.glob("*.json")})
    if not names:
        print("no metrics files to compare")
        return 1
    differ = 0
    for name in names:
        pa, pb = a / name, b / name
        if not pa.exists() or not pb.exists():
            print(f"{name}: only in {'after' if not pa.exists() else 'before'}")
            differ += 1
            continue
        ma, mb = load(pa), load(pb)
        keys = sorted((set(ma) | set(mb)) - TIMINGS)
        diffs = [(k, ma.get(k, "<absent>"), mb.get(k, "<absent>")) for k in keys
                 if ma.get(k, "<absent>") != mb.get(k, "<absent>")]
        if diffs:
            differ += 1
            if args.markdown:
                print(f"\n**{name[:-len('.json')]}**\n\n| metric | before | after |\n|---|---|---|")
                for k, x, y in diffs:
                    print(f"| {k} | {short(x)} | {short(y)} |")
            else:
                print(f"{name}: {len(diffs)} metrics differ")
                for k, x, y in diffs:
                    print(f"    {k}: {x} -> {y}")
    print(f"{len(names) - differ} of {len(names)} identical (timings aside)")
    return 1 if differ else 0


def table(args):
    """The side-by-side tables of one run: a table per scenario, a column per strategy."""
    run_dir = pathlib.Path(args.dir)
    found = {}
    for path in run_dir.glob("*.json"):
        scenario, strategy = path.stem.rsplit(".", 1)
        found.setdefault(scenario, {})[strategy] = json.loads(path.read_text())
    if not found:
        print(f"no metrics files in {run_dir}")
        return 1

    def mm(v):
        return "–" if v is None else f"{1e3 * v:.1f}"

    def mrad(v):
        return "–" if v is None else f"{1e3 * v:.2f}"

    def plain(v, digits=None):
        if v is None:
            return "–"
        return f"{v:.{digits}f}" if digits is not None else str(v)

    rows = [
        ("min clearance, mm", lambda m: mm(m.get("min_clearance_m")), "min_clearance_m"),
        ("penetration ticks", lambda m: plain(m.get("penetration_ticks")), None),
        ("ticks below safety", lambda m: plain(m.get("ticks_below_safety")), None),
        ("tracking RMS, mm", lambda m: mm(m.get("tracking_rms_m")), None),
        ("tracking RMS free, mm", lambda m: mm(m.get("tracking_rms_free_m")), None),
        ("jitter > 2 Hz, mrad", lambda m: mrad(m.get("jitter_peak_above_2hz_rad")), None),
        ("joint / vel / acc violation ticks", lambda m: " / ".join(
            plain(m.get(k)) for k in ("joint_limit_violation_ticks",
                                      "velocity_limit_violation_ticks",
                                      "acceleration_limit_violation_ticks")), None),
        ("clamped commands", lambda m: plain(m.get("clamped_commands")), None),
        ("fallback / degraded ticks", lambda m: "–" if m.get("fallback_ticks") is None
         else f"{m['fallback_ticks']} / {plain(m.get('degraded_ticks'))}", None),
        ("margin exit, s", lambda m: plain(m.get("margin_exit_s"), 2), "margin_exit_s"),
        ("recovery, s", lambda m: plain(m.get("recovery_s"), 2), "recovery_s"),
        ("planner compute p50 / p99, us", lambda m: "–" if m.get("planner_compute_us_p50") is None
         else f"{m['planner_compute_us_p50']:.0f} / {m['planner_compute_us_p99']:.0f}", None),
        ("planner replans / late ticks", lambda m: "–" if m.get("planner_replans") is None
         else f"{m['planner_replans']} / {m['planner_late_ticks']}", None),
        ("plan status / iterations / solve s", lambda m: "–" if m.get("plan_status") is None
         else f"{m['plan_status']} / {m['plan_iterations']} / {m['plan_solve_s']:.2f}", None),
    ]
    for scenario in sorted(found):
        by = found[scenario]
        strategies = [s for s in STRATEGIES if s in by] + sorted(set(by) - set(STRATEGIES))
        print(f"\n**{scenario}**\n")
        print("| metric | " + " | ".join(strategies) + " |")
        print("|---|" + "---|" * len(strategies))
        for label, cell, only_if in rows:
            # A row that no strategy has a value for (no obstacle, no start inside the
            # margin, nothing leaving the path) is left out.
            if only_if and all(by[s].get(only_if) is None for s in strategies):
                continue
            print(f"| {label} | " + " | ".join(cell(by[s]) for s in strategies) + " |")
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run every scenario under every strategy")
    r.add_argument("--zenarm", default=str(ROOT / "target" / "release" / "zenarm"))
    r.add_argument("--out", required=True)
    r.add_argument("--strategies", nargs="*")
    r.add_argument("--scenarios", nargs="*", help="scenario file stems")
    c = sub.add_parser("compare", help="compare two runs' metrics, timings aside")
    c.add_argument("before")
    c.add_argument("after")
    c.add_argument("--markdown", action="store_true",
                   help="print the differences as one markdown table per file")
    t = sub.add_parser("table", help="one run's side-by-side tables, in markdown")
    t.add_argument("dir")
    args = parser.parse_args()
    sys.exit({"run": run, "compare": compare, "table": table}[args.command](args))


if __name__ == "__main__":
    main()
