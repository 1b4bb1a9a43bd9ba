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

# tick KIND ENDPOINT: the sim's tick now, as the viewer sees it.
tick() {
    # shellcheck disable=SC2046
    "$zenarm" watch --once --timeout 10 $(client_args "$1" viewer) --connect "$2" |
        awk '$1 == "tick" { print $2; exit }'
}

one_run() {
    local kind=$1
    # shellcheck disable=SC2046
    "$zenarm" router $(router_args "$kind") >"$work/router.out" 2>/dev/null &
    pids=("$!")
    local endpoint=""
    for _ in $(seq 100); do
        endpoint=$(sed -n 's/^listening on //p' "$work/router.out" | head -n 1)
        [ -n "$endpoint" ] && break
        sleep 0.05
    done
    [ -n "$endpoint" ] || { echo "$kind: the router did not start" >&2; return 1; }
    # shellcheck disable=SC2046
    "$zenarm" up --only sim --mode lockstep $(client_args "$kind" sim) --connect "$endpoint" \
        >/dev/null 2>&1 &
    pids+=("$!")
    # shellcheck disable=SC2046
    "$zenarm" up --only reactive $(client_args "$kind" reactive) --connect "$endpoint" \
        >/dev/null 2>&1 &
    pids+=("$!")
    tick "$kind" "$endpoint" >/dev/null # the sim is up
    sleep 2                              # and the reactive controller answers
    local t0 k0 t1 k1
    t0=$(date +%s.%N)
    k0=$(tick "$kind" "$endpoint")
    sleep "$secs"
    t1=$(date +%s.%N)
    k1=$(tick "$kind" "$endpoint")
    for pid in "${pids[@]}"; do kill -INT "$pid" 2>/dev/null || true; done
    for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
    pids=()
    awk -v k="$kind" -v a="$k0" -v b="$k1" -v s="$t0" -v e="$t1" \
        'BEGIN { r = (b - a) / (e - s); printf "%-9s %8.0f ticks/s  realtime factor %5.2f  (%d ticks in %.2f s)\n", k, r, r / 240, b - a, e - s }' |
        tee -a "$work/results"
}

kinds=(tcp-acl tls-acl tcp-open tls-open)
for round in $(seq "$runs"); do
    if ((round % 2)); then order=("${kinds[@]}"); else order=(tls-open tcp-open tls-acl tcp-acl); fi
    for kind in "${order[@]}"; do one_run "$kind"; done
done
echo "medians over $runs runs of $secs s:"
for kind in "${kinds[@]}"; do
    awk -v k="$kind" '$1 == k { print $2 }' "$work/results" | sort -n |
        awk -v k="$kind" '{ v[NR] = $1 } END { m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2; printf "%-9s %8.0f ticks/s  realtime factor %5.2f\n", k, m, m / 240 }'
done
