//! Links with cortex-m-rt's link.x and this board's memory.x, and embeds the inputs file that the
//! host wrote (COVEY_MCU_INPUTS: a path). There is no default: the inputs are exported from a host
//! run at the time of the check, so that they cannot go stale (`covey rehearse` writes them).

use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out.join("memory.x"), include_bytes!("memory.x")).expect("OUT_DIR is writable");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=COVEY_MCU_INPUTS");
    let Some(inputs) = std::env::var_os("COVEY_MCU_INPUTS") else {
        eprintln!(
            "covey-mcu: COVEY_MCU_INPUTS is not set. The firmware runs robot steps exported from a host run; \
             build and run it with `covey rehearse manifests/mcu-crazyflie.toml` (docs/REHEARSAL.md), \
             or set COVEY_MCU_INPUTS to an inputs file that covey rehearse wrote (<out>/mcu/inputs.bin)."
        );
        std::process::exit(1);
    };
    let inputs = PathBuf::from(inputs);
    println!("cargo:rerun-if-changed={}", inputs.display());
    if let Err(e) = std::fs::copy(&inputs, out.join("inputs.bin")) {
        eprintln!("covey-mcu: cannot read COVEY_MCU_INPUTS={}: {e}", inputs.display());
        std::process::exit(1);
    }
}
