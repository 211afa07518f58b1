#!/usr/bin/env bash
# `covey bench --hosts` and iceoryx2's Zenoh tunnel baseline one after the other, on the same
# machine in the same minutes, into one folder (root, `ip netns`):
#   bench/tunnel/run.sh [OUT] [--quick]
# OUT (default target/bench-tunnel) gets hosts/ (covey, raw Zenoh, UDP: hosts.md) and tunnel/
# (the tunnel woken as `iox2 link tunnel zenoh --reactive`, and polled every 50 us: tunnel.md),
# and uptime.txt. Needs target/release/covey (`cargo build --release -p covey`) and the tunnel's
# own build (`cd bench/tunnel && nice -n 10 cargo build --release`, into target/tunnel).
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
out="${1:-$root/target/bench-tunnel}"
quick="${2:-}"
# COVEY: another covey binary (e.g. a copy, while someone rebuilds target/release/covey).
covey="${COVEY:-$root/target/release/covey}"
tunnel="$root/target/tunnel/release/covey-tunnel-bench"
for b in "$covey" "$tunnel"; do
    if ! [ -x "$b" ]; then
        echo "run.sh: $b is not built (see the comment at the top of this script)" >&2
        exit 2
    fi
done
mkdir -p "$out"
ticks=2000
hosts_flags=()
if [ "$quick" = "--quick" ]; then
    ticks=300
    hosts_flags=(--quick)
fi
{ date -u; uptime; } >"$out/uptime.txt"
"$covey" bench --hosts "${hosts_flags[@]}" --out "$out/hosts"
uptime >>"$out/uptime.txt"
"$tunnel" run --out "$out/tunnel" --ticks "$ticks" --interval-us 2000 --robots 10
uptime >>"$out/uptime.txt"
cat "$out/uptime.txt"
