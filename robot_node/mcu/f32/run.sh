#!/usr/bin/env bash
# The f32 study of docs/REHEARSAL.md ("f64 or f32 on the Cortex-M4F"). covey-core is f64; its f32
# build here is mechanical: a copy of runtime/core/src with every f64 turned into f32 and every libm
# function into its f32 variant (sed), as a crate covey-core-f32. Then:
#   1. the paper's 20-robot run in f64 and in f32 on the host (study/), from the positions of a
#      `covey simulate --preset paper-consensus` run, whose last step the f64 loop must reproduce;
#   2. the firmware with the f32 core, on the inputs of `covey rehearse manifests/mcu-crazyflie.toml`,
#      in QEMU: instructions per step beside the f64 firmware's.
# Usage: robot_node/mcu/f32/run.sh (needs target/release/covey, the thumbv7em-none-eabihf target and
# qemu-system-arm). Everything it generates goes to robot_node/mcu/f32/target.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../.." && pwd)
gen=$here/target
covey=${COVEY:-$root/target/release/covey}
[ -x "$covey" ] || { echo "run.sh: build covey first (cargo build --release)" >&2; exit 1; }
rm -rf "$gen/covey-core-f32" "$gen/covey-mcu-f32"
mkdir -p "$gen/covey-core-f32" "$gen/covey-mcu-f32"

# The f32 core.
cp -r "$root/runtime/core/src" "$gen/covey-core-f32/src"
find "$gen/covey-core-f32/src" -name '*.rs' -print0 |
    xargs -0 sed -i -E 's/\bf64\b/f32/g; s/_f64\b/_f32/g; s/libm::([a-z0-9_]+)\(/libm::\1f(/g'
cat > "$gen/covey-core-f32/Cargo.toml" <<'TOML'
[package]
name = "covey-core-f32"
version = "0.1.0"
edition = "2021"
publish = false
[features]
std = []
delaunay = []
[dependencies]
libm = "0.2"
TOML

# The firmware on it: covey_core is the f32 crate, and the firmware's float `Real` is f32.
(cd "$root/robot_node/mcu" && cp -r Cargo.toml Cargo.lock build.rs memory.x src .cargo "$gen/covey-mcu-f32/")
sed -i -E 's|^covey-core = .*|covey-core = { package = "covey-core-f32", path = "../covey-core-f32" }|' \
    "$gen/covey-mcu-f32/Cargo.toml"
sed -i -E 's/^pub type Real = f64;/pub type Real = f32;/' "$gen/covey-mcu-f32/src/inputs.rs"
grep -q '^pub type Real = f32;' "$gen/covey-mcu-f32/src/inputs.rs"

echo "== 1. the paper's run, f64 and f32 (host)"
"$covey" simulate --preset paper-consensus --out "$gen/simulate" --no-figures -q
# The host's own triple: robot_node/mcu/.cargo/config.toml would make it the Cortex-M.
host=$(rustc -vV | sed -n 's/^host: //p')
(cd "$here/study" && cargo run --release -q --target "$host" --target-dir "$gen/study" -- "$gen/simulate/trajectory.csv")

echo "== 2. instructions per step on the Cortex-M4F (QEMU -icount), f64 and f32"
"$covey" rehearse "$root/manifests/mcu-crazyflie.toml" --out "$gen/rehearse" -q > /dev/null
(cd "$gen/covey-mcu-f32" && COVEY_MCU_INPUTS="$gen/rehearse/mcu/inputs.bin" \
    cargo build --release -q --target thumbv7em-none-eabihf --target-dir "$gen/covey-mcu-f32/target")
elf32=$gen/covey-mcu-f32/target/thumbv7em-none-eabihf/release/covey-mcu
qemu-system-arm -M netduinoplus2 -nographic -monitor none -semihosting-config enable=on,target=native \
    -icount shift=0,align=off,sleep=off -kernel "$elf32" > "$gen/firmware-f32.txt"
summary() {
    awk -v label="$1" '
        /^calibration/ { per_tick = ($4 - $2) / ($5 - $3) }
        /^step/ { printf "%s step %5d: %9.0f + %8.0f instructions\n", label, $2, $6 * per_tick, $8 * per_tick }' "$2"
}
summary f64 "$gen/rehearse/mcu/firmware.txt"
summary f32 "$gen/firmware-f32.txt"
for f in "$root/robot_node/mcu/target/thumbv7em-none-eabihf/release/covey-mcu" "$elf32"; do
    llvm-size "$f" 2>/dev/null | tail -n 1 || true
done
# The f32 step's result beside the f64 one, step by step (largest relative difference of a value).
paste -d'\n' <(grep '^bits' "$gen/rehearse/mcu/firmware.txt") <(grep '^bits' "$gen/firmware-f32.txt") |
    python3 -c '
import struct, sys
lines = sys.stdin.read().split("\n")
for a, b in zip(lines[0::2], lines[1::2]):
    if not a: break
    va = [struct.unpack("<d", bytes.fromhex(h)[::-1])[0] for h in a.split()[2:]]
    vb = [struct.unpack("<d", bytes.fromhex(h)[::-1])[0] for h in b.split()[2:]]
    pos = max(abs(x - y) for x, y in zip(va[:2], vb[:2]))
    est = max(abs(x - y) / max(abs(x), 1e-300) for x, y in zip(va[2:11], vb[2:11]))
    print(f"step {a.split()[1]:>5}: next position differs by {pos:.2e}, estimate by {est:.2e} relative")
'
