#!/usr/bin/env bash
# civs bench udp on loopback and across a veth pair into a network namespace, one after the
# other, with the same model blob: the latency table of README.md and docs/hil.md.
#
#   scripts/bench-udp.sh [BLOB] [OUT_DIR]      (root, for the namespace; after a release build)
#
# BLOB defaults to the shipped model; OUT_DIR (default runs/bench-udp) gets loopback.json,
# veth.json and the namespaced civs-obu's obu.log / obu.err. The namespace and the veth pair are removed on every exit path.
set -euo pipefail
cd "$(dirname "$0")/.."
blob=${1:-model/artifacts/model.blob}
out=${2:-runs/bench-udp}
bin=target/release
[ -x "$bin/civs" ] && [ -x "$bin/civs-obu" ] || {
    echo "build first: cargo build --release --bin civs --bin civs-obu" >&2
    exit 2
}
mkdir -p "$out"
ns=civs-bench-$$
obu_pid=
cleanup() {
    set +e
    if [ -n "$obu_pid" ]; then
        kill "$obu_pid" 2>/dev/null
        wait "$obu_pid" 2>/dev/null
    fi
    ip netns del "$ns" 2>/dev/null
    ip link del "vhb$$" 2>/dev/null
    return 0
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
[ "$(id -u)" = 0 ] || {
    echo "run as root: the veth pair and the namespace need it" >&2
    exit 2
}

echo "== $(date -u '+%Y-%m-%d %H:%M UTC'), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== loopback"
"$bin/civs" bench udp --model "$blob" --json "$out/loopback.json"

echo "== veth pair into namespace $ns"
ip netns add "$ns"
ip link add vhb$$ type veth peer name vob$$
ip link set vob$$ netns "$ns"
ip addr add 10.214.0.1/30 dev vhb$$
ip link set vhb$$ up
ip netns exec "$ns" ip addr add 10.214.0.2/30 dev vob$$
ip netns exec "$ns" ip link set vob$$ up
ip netns exec "$ns" ip link set lo up
ip netns exec "$ns" "$bin/civs-obu" --model "$blob" --udp 10.214.0.2:7000 \
    >"$out/obu.log" 2>"$out/obu.err" &
obu_pid=$!
# civs-obu prints "civs-obu ready udp ADDR" once it listens.
for _ in $(seq 50); do grep -q '^civs-obu ready udp ' "$out/obu.log" && break; sleep 0.1; done
grep -q '^civs-obu ready udp ' "$out/obu.log" || {
    echo "civs-obu did not start in the namespace:" >&2
    cat "$out/obu.err" >&2
    exit 1
}
"$bin/civs" bench udp --connect 10.214.0.2:7000 --model "$blob" --json "$out/veth.json"
