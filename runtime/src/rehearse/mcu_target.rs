//! The target's side of the MCU check: build the firmware with the inputs file, run it in QEMU,
//! read its ELF's sections and parse what it printed over semihosting.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Builds the firmware in `dir` for `target` with `inputs` embedded; returns the ELF's path.
///
/// # Errors
/// cargo is missing, the target is not installed, or the build failed (with cargo's last lines).
pub fn build(dir: &Path, target: &str, inputs: &Path) -> Result<PathBuf, String> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let target_dir = dir.join("target");
    let mut cmd = Command::new(&cargo);
    cmd.args(["build", "--release", "--target", target, "--target-dir"])
        .arg(&target_dir)
        .current_dir(dir)
        .env("COVEY_MCU_INPUTS", inputs)
        .stdin(Stdio::null());
    // The host's flags (say, -C target-cpu=native) must not reach a Cortex-M build.
    for var in ["RUSTFLAGS", "CARGO_ENCODED_RUSTFLAGS", "CARGO_BUILD_RUSTFLAGS", "CARGO_BUILD_TARGET"] {
        cmd.env_remove(var);
    }
    let out = cmd.output().map_err(|e| {
        format!(
            "cannot run cargo ({}) to build the firmware in {}: {e}",
            cargo.to_string_lossy(),
            dir.display()
        )
    })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        if err.contains("target may not be installed") || err.contains("can't find crate for `core`") {
            return Err(format!(
                "the Rust target {target} is not installed (rustup target add {target}), so the firmware cannot be built"
            ));
        }
        let tail: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).rev().take(6).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        return Err(format!("building the firmware in {} failed: {}", dir.display(), tail.join(" | ")));
    }
    let package = std::fs::read_to_string(dir.join("Cargo.toml"))
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .and_then(|t| t.get("package")?.get("name")?.as_str().map(str::to_string))
        .ok_or_else(|| format!("{} names no package", dir.join("Cargo.toml").display()))?;
    let elf = target_dir.join(target).join("release").join(package);
    if !elf.exists() {
        return Err(format!("cargo built the firmware but {} is missing", elf.display()));
    }
    Ok(elf)
}

/// What QEMU's run printed and how it ended.
#[derive(Clone, Debug)]
pub struct QemuRun {
    pub command: String,
    pub stdout: String,
    pub stderr: String,
    pub status: Option<i32>,
    pub timed_out: bool,
}

/// Runs `elf` on QEMU's `machine` with semihosting and `-icount shift=0` (every instruction one
/// nanosecond of virtual time, so that the firmware's clock counts instructions).
///
/// # Errors
/// qemu-system-arm is not installed or cannot be started.
pub fn run_qemu(elf: &Path, machine: &str, timeout: Duration) -> Result<QemuRun, String> {
    let qemu = "qemu-system-arm";
    let args = [
        "-M",
        machine,
        "-nographic",
        "-monitor",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
        "-icount",
        "shift=0,align=off,sleep=off",
        "-kernel",
    ];
    let command = format!("{qemu} {} {}", args.join(" "), elf.display());
    let mut child = match Command::new(qemu)
        .args(args)
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
    {
        Ok(c) => c,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(format!(
                "{qemu} is not installed (apt-get install qemu-system-arm), so the firmware cannot be run"
            ))
        }
        Err(e) => return Err(format!("cannot start {qemu}: {e}")),
    };
    let readers = [child.stdout.take().map(reader), child.stderr.take().map(reader)];
    let start = Instant::now();
    let mut timed_out = false;
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s.code(),
            Ok(None) if start.elapsed() > timeout => {
                timed_out = true;
                let _ = child.kill();
                break child.wait().ok().and_then(|s| s.code());
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(format!("waiting for {qemu}: {e}")),
        }
    };
    let [out, err] = readers.map(|r| r.and_then(|h| h.join().ok()).unwrap_or_default());
    Ok(QemuRun { command, stdout: out, stderr: err, status, timed_out })
}

fn reader(mut pipe: impl std::io::Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = pipe.read_to_end(&mut s);
        String::from_utf8_lossy(&s).into_owned()
    })
}

/// The sizes of an ELF's allocated sections, bytes.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Sections {
    /// Each allocated section by name.
    pub by_name: BTreeMap<String, u64>,
    /// What is stored in flash: every allocated section with contents (.data's initial values too).
    pub flash: u64,
    /// What occupies RAM statically: sections placed at `ram_start` or above (.data, .bss, .uninit).
    pub ram_static: u64,
}

/// Reads the section headers of a 32-bit little-endian ELF; sections at `ram_start` or above are
/// RAM, the others flash (with .data's load image counted in flash as well).
///
/// # Errors
/// The file cannot be read or is not such an ELF.
pub fn sections(elf: &Path, ram_start: u64) -> Result<Sections, String> {
    let b = std::fs::read(elf).map_err(|e| format!("cannot read {}: {e}", elf.display()))?;
    let bad = || format!("{} is not a 32-bit little-endian ELF", elf.display());
    if b.len() < 52 || &b[..4] != b"\x7fELF" || b[4] != 1 || b[5] != 1 {
        return Err(bad());
    }
    let u16_at = |o: usize| b.get(o..o + 2).map(|s| u16::from_le_bytes([s[0], s[1]]) as usize);
    let u32_at = |o: usize| b.get(o..o + 4).map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as u64);
    let shoff = u32_at(0x20).ok_or_else(bad)? as usize;
    let (entsize, count, strndx) =
        (u16_at(0x2e).ok_or_else(bad)?, u16_at(0x30).ok_or_else(bad)?, u16_at(0x32).ok_or_else(bad)?);
    let header = |i: usize| -> Option<[u64; 6]> {
        let o = shoff + i * entsize;
        Some([u32_at(o)?, u32_at(o + 4)?, u32_at(o + 8)?, u32_at(o + 12)?, u32_at(o + 16)?, u32_at(o + 20)?])
    };
    let names = header(strndx).ok_or_else(bad)?[4] as usize;
    let mut out = Sections::default();
    for i in 0..count {
        let [name, kind, flags, addr, _offset, size] = header(i).ok_or_else(bad)?;
        const SHF_ALLOC: u64 = 2;
        const SHT_NOBITS: u64 = 8;
        if flags & SHF_ALLOC == 0 || size == 0 {
            continue;
        }
        let start = names + name as usize;
        let end = b[start.min(b.len())..].iter().position(|&c| c == 0).map_or(b.len(), |n| start + n);
        let label = String::from_utf8_lossy(b.get(start..end).unwrap_or_default()).into_owned();
        if addr >= ram_start {
            out.ram_static += size;
        }
        if kind != SHT_NOBITS {
            out.flash += size;
        }
        *out.by_name.entry(label).or_default() += size;
    }
    Ok(out)
}

/// One step as the firmware reported it.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FirmwareStep {
    pub step: u64,
    pub neighbours: u64,
    pub ticks_evaluate: u64,
    pub ticks_advance: u64,
    pub allocations: u64,
    /// Stack the step used below its caller's frame, bytes.
    pub stack: u64,
    #[serde(skip)]
    pub bits: Vec<u64>,
}

/// Everything the firmware printed, parsed.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FirmwareReport {
    pub inputs_digest: u64,
    pub heap_size: u64,
    /// (instructions, ticks) of the two calibration loops.
    pub calibration: [(u64, u64); 2],
    pub heap_controller: u64,
    pub heap_startup: u64,
    pub allocations_startup: u64,
    pub stack_startup: u64,
    pub steps: Vec<FirmwareStep>,
    pub heap_peak: u64,
    pub stack_total: u64,
    pub finished: bool,
    pub errors: Vec<String>,
}

impl FirmwareReport {
    /// Instructions per SysTick tick, from the two calibration loops (their difference cancels
    /// the cost of reading the clock).
    pub fn instructions_per_tick(&self) -> Option<f64> {
        let [(i0, t0), (i1, t1)] = self.calibration;
        (t1 > t0 && i1 > i0).then(|| (i1 - i0) as f64 / (t1 - t0) as f64)
    }

    /// The instructions `ticks` SysTick ticks stand for (none without a calibration).
    pub fn instructions(&self, ticks: u64) -> Option<f64> {
        self.instructions_per_tick().map(|k| ticks as f64 * k)
    }
}

/// Parses the firmware's lines (`key value` pairs after a first word; see its `main.rs`).
pub fn parse(stdout: &str) -> FirmwareReport {
    let mut r = FirmwareReport::default();
    for line in stdout.lines() {
        let mut words = line.split_whitespace();
        let Some(first) = words.next() else { continue };
        let rest: Vec<&str> = words.collect();
        let kv = |key: &str| -> u64 {
            rest.windows(2).find(|w| w[0] == key).and_then(|w| w[1].parse().ok()).unwrap_or(0)
        };
        match first {
            "covey-mcu" => {
                r.inputs_digest = rest
                    .windows(2)
                    .find(|w| w[0] == "inputs")
                    .and_then(|w| u64::from_str_radix(w[1], 16).ok())
                    .unwrap_or(0);
                r.heap_size = kv("heap-size");
            }
            "calibration" => {
                let n: Vec<u64> = rest.iter().filter_map(|w| w.parse().ok()).collect();
                if let [i0, t0, i1, t1] = n[..] {
                    r.calibration = [(i0, t0), (i1, t1)];
                }
            }
            "start-up" => {
                r.heap_controller = kv("heap-controller");
                r.heap_startup = kv("heap-total");
                r.allocations_startup = kv("allocations");
                r.stack_startup = kv("stack-total");
            }
            "step" => r.steps.push(FirmwareStep {
                step: rest.first().and_then(|w| w.parse().ok()).unwrap_or(0),
                neighbours: kv("neighbours"),
                ticks_evaluate: kv("ticks-evaluate"),
                ticks_advance: kv("ticks-advance"),
                allocations: kv("allocations"),
                stack: kv("stack"),
                bits: Vec::new(),
            }),
            "bits" => {
                let step: Option<u64> = rest.first().and_then(|w| w.parse().ok());
                let bits = rest.iter().skip(1).filter_map(|w| u64::from_str_radix(w, 16).ok()).collect();
                match r.steps.last_mut() {
                    Some(s) if Some(s.step) == step => s.bits = bits,
                    _ => r.errors.push(format!("a `bits` line without its `step` line: {line}")),
                }
            }
            "done" => {
                r.heap_peak = kv("heap-peak");
                r.stack_total = kv("stack-total");
                r.finished = true;
            }
            "error" => r.errors.push(rest.join(" ")),
            _ => {}
        }
    }
    r
}
