#!/bin/bash
# What TLS costs the lockstep round trip: the sim (lockstep) and the reactive
# controller as separate processes, each a client of a router process, and a viewer
# reading the sim's tick twice, SECONDS apart. Every tick is one round trip through the
# router: JointState sim -> router -> reactive, JointTarget reactive -> router -> sim.
# Four routers, in turns (RUNS rounds, the order alternating):
#   tcp-acl   config/zenoh/acl-router.json5 (user/password, TCP)
#   tls-acl   config/zenoh/tls-router.json5 (mutual TLS, the same ACL)
#   tcp-open  no config (zenarm router: open, TCP)
#   tls-open  TLS with client certificates, no ACL
# Certificates are made for the run with make-certs.sh in a temporary folder, removed
# at the end. Ports are chosen by the OS. Prints one line per run and the medians.
#
#   bash config/zenoh/bench-tls.sh [RUNS] [SECONDS]     # from the repository root
#
# ZENARM=path/to/zenarm picks the binary (default: zenarm on PATH). Run it on a quiet
# machine: it measures throughput, and another build halves it.
set -euo pipefail

runs=${1:-5}
secs=${2:-10}
zenarm=${ZENARM:-zenarm}
work=$(mktemp -d)
pids=()

cleanup() {
    for pid in "${pids[@]}"; do kill -INT "$pid" 2>/dev/null || true; done
    sleep 0.5
    for pid in "${pids[@]}"; do kill -KILL "$pid" 2>/dev/null || true; done
    rm -rf "$work"
}
trap cleanup EXIT

ROLES="sim reactive viewer" sh config/zenoh/make-certs.sh "$work/certs" localhost 127.0.0.1 \
    >/dev/null 2>&1
for f in tls-router tls-client-sim tls-client-reactive tls-client-viewer; do
    sed "s|\"certs/|\"$work/certs/|" "config/zenoh/$f.json5" >"$work/$f.json5"
done
cat >"$work/tls-open-router.json5" <<EOF
{
  mode: "router",
  scouting: { multicast: { enabled: false }, gossip: { enabled: false }, delay: 0 },
  transport: { link: { tls: {
    root_ca_certificate: "$work/certs/ca.pem",
    listen_certificate: "$work/certs/router.pem",
    listen_private_key: "$work/certs/router-key.pem",
    enable_mtls: true,
  } } },
}
EOF

# client_args KIND ROLE: the options a node or the viewer of ROLE needs.
client_args() {
    case $1 in
        tcp-acl) echo "--zenoh-config config/zenoh/acl-client-$2.json5" ;;
        tls-acl | tls-open) echo "--zenoh-config $work/tls-client-$2.json5" ;;
        tcp-open) echo "--zenoh-mode client" ;;
    esac
}

router_args() {
    case $1 in
        tcp-acl) echo "--zenoh-config config/zenoh/acl-router.json5 --listen tcp/127.0.0.1:0" ;;
        tls-acl) echo "--zenoh-config $work/tls-router.json5 --listen tls/127.0.0.1:0" ;;
        tcp-open) echo "--listen tcp/127.0.0.1:0" ;;
        tls-open) echo "--zenoh-config $work/tls-open-router.json5 --listen tls/127.0.0.1:0" ;;
    esac
}

# Stops this run's router and nodes.
stop_all() {
    for pid in "${pids[@]}"; do kill -INT "$pid" 2>/dev/null || true; done
    for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
    pids=()
}

# tick KIND ENDPOINT: the sim's tick now, as the viewer sees it.
tick() {
    # shellcheck disable=SC2046
    "$zenarm" watch --once --timeout 10 $(client_args "$1" viewer) --connect "$2" |
        awk '$1 == "tick" { print $2; exit }'
}

one_run() {
    local kind=$1
    # shellcheck disable=SC2046
    # A new file each run: reading before the new router has written must not find the
    # last one's locator.
    local out
    out=$(mktemp -p "$work" router.XXXXXX)
    "$zenarm" router $(router_args "$kind") >"$out" 2>/dev/null &
    pids=("$!")
    local endpoint=""
    for _ in $(seq 100); do
        endpoint=$(sed -n 's/^listening on //p' "$out" | head -n 1)
        [ -n "$endpoint" ] && break
        sleep 0.05
    done
    [ -n "$endpoint" ] || { echo "$kind: the router did not start" >&2; stop_all; return 1; }
    # shellcheck disable=SC2046
    "$zenarm" up --only sim --mode lockstep $(client_args "$kind" sim) --connect "$endpoint" \
        >/dev/null 2>&1 &
    pids+=("$!")
    # shellcheck disable=SC2046
    "$zenarm" up --only reactive $(client_args "$kind" reactive) --connect "$endpoint" \
        >/dev/null 2>&1 &
    pids+=("$!")
    # The sim is up (a few tries: on a busy machine the processes take a while).
    local up=""
    for _ in 1 2 3 4 5; do
        up=$(tick "$kind" "$endpoint" 2>/dev/null || true)
        [ -n "$up" ] && break
        sleep 1
    done
    [ -n "$up" ] || { echo "$kind: the sim did not come up" >&2; stop_all; return 1; }
    sleep 2 # and the reactive controller answers
    local t0 k0 t1 k1
    t0=$(date +%s.%N)
    k0=$(tick "$kind" "$endpoint")
    sleep "$secs"
    t1=$(date +%s.%N)
    k1=$(tick "$kind" "$endpoint")
    stop_all
    awk -v k="$kind" -v a="$k0" -v b="$k1" -v s="$t0" -v e="$t1" \
        'BEGIN { r = (b - a) / (e - s); printf "%-9s %8.0f ticks/s  realtime factor %5.2f  (%d ticks in %.2f s)\n", k, r, r / 240, b - a, e - s }' |
        tee -a "$work/results"
}

kinds=(tcp-acl tls-acl tcp-open tls-open)
for round in $(seq "$runs"); do
    if ((round % 2)); then order=("${kinds[@]}"); else order=(tls-open tcp-open tls-acl tcp-acl); fi
    for kind in "${order[@]}"; do
        printf '%-5s ' "$round" >>"$work/results"
        one_run "$kind" || echo "$kind-failed" | tee -a "$work/results"
    done
done
median() { sort -n | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }
echo "medians over $runs runs of $secs s:"
for kind in "${kinds[@]}"; do
    m=$(awk -v k="$kind" '$2 == k { print $3 }' "$work/results" | median)
    awk -v k="$kind" -v m="$m" 'BEGIN { printf "%-9s %8.0f ticks/s  realtime factor %5.2f\n", k, m, m / 240 }'
done
# TLS against TCP within each round (the two ran a minute apart at most): the median
# of the ratios is less sensitive to a machine whose load changes between rounds.
for pair in "tls-acl tcp-acl" "tls-open tcp-open"; do
    set -- $pair
    r=$(awk -v a="$1" -v b="$2" '$2 == a { x[$1] = $3 } $2 == b { y[$1] = $3 }
        END { for (k in x) if (k in y) print x[k] / y[k] }' "$work/results" | median)
    echo "$1 / $2 ticks/s, median of the per-round ratios: $r"
done
