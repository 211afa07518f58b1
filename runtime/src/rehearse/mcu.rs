//! `[mcu]` of a manifest: the robot's control step on a microcontroller. One robot's steps are
//! exported from a host run of the scenario ([`mcu_export`](super::mcu_export)), the firmware is
//! built with them and run in QEMU ([`mcu_target`](super::mcu_target)); its results must have the
//! host's bits, and its flash, RAM, stack, heap, allocations and step time are judged against the
//! manifest's `[mcu.budgets]`.
//!
//! QEMU counts instructions, not cycles: the step time is instructions x the manifest's
//! `cycles_per_instruction` / `clock_mhz`, an estimate whose assumption is the manifest's.

use super::manifest::McuEntry;
use super::mcu_export::{self, Export};
use super::mcu_report::{self, McuReport};
use super::mcu_target::{self, FirmwareReport, Sections};
use super::{Deployment, RehearseError};
use covey_node::check::Check;
use std::path::Path;
use std::time::Duration;

/// RAM of the STM32F4 family (and every Cortex-M) starts here; below is flash.
const RAM_START: u64 = 0x2000_0000;

/// What the MCU part of a rehearsal found.
#[derive(Debug)]
pub struct McuOutcome {
    pub budgets: Vec<Check>,
    /// For rehearsal.json's `mcu`.
    pub report: McuReport,
}

fn err(e: impl std::fmt::Display) -> RehearseError {
    RehearseError::Mcu(e.to_string())
}

/// Exports, builds, runs and judges; writes `mcu/` (inputs.bin, firmware.elf, firmware.txt) in `out`.
///
/// # Errors
/// Something needed is missing (cargo, the Rust target, qemu-system-arm) or the host run failed:
/// the check could not be made at all (a failed check is a no-go, not an error).
pub fn rehearse(
    d: &Deployment,
    mcu: &McuEntry,
    out: &Path,
    quiet: bool,
) -> Result<McuOutcome, RehearseError> {
    let dir = out.join("mcu");
    std::fs::create_dir_all(&dir).map_err(|e| err(format!("cannot create {}: {e}", dir.display())))?;
    let dir = dir.canonicalize().map_err(|e| err(format!("{}: {e}", dir.display())))?;
    let say = |s: &str| {
        if !quiet {
            eprintln!("covey rehearse: mcu: {s}");
        }
    };
    say(&format!("exporting robot {}'s steps {:?} from a host run", mcu.robot, mcu.steps));
    let export = mcu_export::export(&d.scenario, mcu.robot, &mcu.steps).map_err(err)?;
    let inputs = export.to_bytes();
    let inputs_path = dir.join("inputs.bin");
    std::fs::write(&inputs_path, &inputs)
        .map_err(|e| err(format!("cannot write {}: {e}", inputs_path.display())))?;
    let named = d.path.parent().unwrap_or(Path::new(".")).join(&mcu.firmware);
    let firmware = named
        .canonicalize()
        .map_err(|e| err(format!("the firmware's folder {} (mcu.firmware): {e}", named.display())))?;
    say(&format!("building {} for {}", firmware.display(), mcu.target));
    // The run uses a copy holding these inputs: another rehearsal sharing the firmware's target
    // folder may rebuild it with its own between the build and the copy (then build again).
    let elf = dir.join("firmware.elf");
    let mut attempts = 0;
    loop {
        let built = mcu_target::build(&firmware, &mcu.target, &inputs_path).map_err(err)?;
        std::fs::copy(&built, &elf).map_err(|e| err(format!("cannot copy {}: {e}", built.display())))?;
        let image = std::fs::read(&elf).map_err(|e| err(format!("cannot read {}: {e}", elf.display())))?;
        attempts += 1;
        if contains(&image, &inputs) {
            break;
        }
        if attempts == 5 {
            return Err(err(format!("{} does not hold the inputs after 5 builds", built.display())));
        }
    }
    let sections = mcu_target::sections(&elf, RAM_START).map_err(err)?;
    say(&format!("running it on QEMU's {}", mcu.machine));
    let run =
        mcu_target::run_qemu(&elf, &mcu.machine, Duration::from_secs_f64(mcu.timeout_s)).map_err(err)?;
    let text = format!("$ {}\n{}{}", run.command, run.stdout, run.stderr);
    let _ = std::fs::write(dir.join("firmware.txt"), text);
    let fw = mcu_target::parse(&run.stdout);
    let mut problems = fw.errors.clone();
    if run.timed_out {
        problems.push(format!("QEMU did not finish in {} s", mcu.timeout_s));
    }
    if run.status != Some(0) {
        problems.push(format!("the firmware exited with {:?}", run.status));
    }
    if !fw.finished {
        problems.push("the firmware did not report `done`".into());
    }
    if fw.inputs_digest != mcu_export::digest(&inputs) {
        problems.push(format!(
            "the firmware ran other inputs (digest {:016x}, these {:016x})",
            fw.inputs_digest,
            mcu_export::digest(&inputs)
        ));
    }
    let budgets = judge(d, mcu, &export, &fw, &sections, inputs.len(), &problems);
    let report = mcu_report::report(mcu, &export, &fw, &sections, &run.command, &problems);
    Ok(McuOutcome { budgets, report })
}

/// Whether `needle` (an inputs file, starting with its magic) occurs in `hay`.
fn contains(hay: &[u8], needle: &[u8]) -> bool {
    let magic = &needle[..mcu_export::MAGIC.len().min(needle.len())];
    hay.windows(magic.len()).enumerate().any(|(i, w)| w == magic && hay[i..].starts_with(needle))
}

/// The name of the i-th value of a step's result (the order of [`mcu_export::ExportedStep`]).
fn value_name(i: usize, m: usize) -> String {
    let names = |base: usize, what: &str| format!("{what}[{}]", i - base);
    match i {
        0 => "next x".into(),
        1 => "next y".into(),
        i if i < 2 + m => names(2, "next estimate"),
        i if i == 2 + m => "control x".into(),
        i if i == 3 + m => "control y".into(),
        i if i == 4 + m => "estimated mass".into(),
        i if i == 5 + m => "estimated offset x".into(),
        i if i == 6 + m => "estimated offset y".into(),
        i if i < 7 + m + m * m => names(7 + m, "Lambda (row-major)"),
        _ => names(7 + m + m * m, "lambda"),
    }
}

/// Steps whose bits equal the host's, and the first difference.
fn compare(export: &Export, fw: &FirmwareReport) -> (usize, Option<String>) {
    let mut same = 0;
    let mut first = None;
    for host in &export.steps {
        let Some(mcu) = fw.steps.iter().find(|s| s.step == host.step) else {
            first.get_or_insert_with(|| format!("step {}: no result from the firmware", host.step));
            continue;
        };
        let expected: Vec<u64> = host.expected.iter().map(|v| v.to_bits()).collect();
        if expected == mcu.bits {
            same += 1;
        } else if first.is_none() {
            let i = expected
                .iter()
                .zip(&mcu.bits)
                .position(|(a, b)| a != b)
                .unwrap_or(expected.len().min(mcu.bits.len()));
            first = Some(match (expected.get(i), mcu.bits.get(i)) {
                (Some(h), Some(f)) => format!(
                    "step {}: {} is {:e} ({h:016x}) on the host, {:e} ({f:016x}) on the MCU",
                    host.step,
                    value_name(i, export.m),
                    f64::from_bits(*h),
                    f64::from_bits(*f)
                ),
                _ => format!(
                    "step {}: {} values on the host, {} on the MCU",
                    host.step,
                    expected.len(),
                    mcu.bits.len()
                ),
            });
        }
    }
    (same, first)
}

fn judge(
    d: &Deployment,
    mcu: &McuEntry,
    export: &Export,
    fw: &FirmwareReport,
    sections: &Sections,
    inputs_len: usize,
    problems: &[String],
) -> Vec<Check> {
    let b = &mcu.budgets;
    let ran = problems.is_empty();
    let kib = |bytes: u64| bytes as f64 / 1024.0;
    let mut out = Vec::new();
    let (same, first) = compare(export, fw);
    let n = export.steps.len();
    let identical = ran && same == n;
    let detail = if !ran {
        problems.join("; ")
    } else if let Some(f) = first {
        format!("first difference: {f}")
    } else {
        format!(
            "robot {}'s steps {:?} of the host run, evaluate + advance on the MCU: every f64 of the result (next state, control, mass and offset, the integrators) has the host's bits",
            export.robot, mcu.steps
        )
    };
    out.push(Check::new(
        "mcu-bits-identical",
        format!("{same} of {n} steps"),
        format!("{n} of {n} steps"),
        identical,
        detail,
    ));
    if let Some(limit) = b.flash_kb {
        let v = kib(sections.flash);
        let parts: Vec<String> = sections.by_name.iter().map(|(k, v)| format!("{k} {v} B")).collect();
        out.push(Check::new(
            "mcu-flash-kb",
            v,
            limit,
            v <= limit,
            format!(
                "the ELF's allocated sections that are stored (all but .bss and .uninit), including the {inputs_len} B inputs file in .rodata; sections: {}",
                parts.join(", ")
            ),
        ));
    }
    let stack = fw.stack_total.max(fw.stack_startup);
    if let Some(limit) = b.ram_kb {
        let v = ran.then(|| kib(sections.ram_static + stack));
        out.push(Check::new(
            "mcu-ram-kb",
            v,
            limit,
            v.is_some_and(|v| v <= limit),
            format!(
                "static RAM {} B (.data, .bss with the {} B heap, .uninit) + the deepest stack {stack} B (painted)",
                sections.ram_static, fw.heap_size
            ),
        ));
    }
    if let Some(limit) = b.stack_kb {
        let v = ran.then(|| kib(stack));
        let step_max = fw.steps.iter().map(|s| s.stack).max().unwrap_or(0);
        out.push(Check::new(
            "mcu-stack-kb",
            v,
            limit,
            v.is_some_and(|v| v <= limit),
            format!(
                "deepest painted stack from the top: start-up {} B, during the steps {} B, of which the step itself (evaluate + advance, below its caller) {step_max} B",
                fw.stack_startup, fw.stack_total
            ),
        ));
    }
    if let Some(limit) = b.heap_kb {
        let v = ran.then(|| kib(fw.heap_peak));
        out.push(Check::new(
            "mcu-heap-kb",
            v,
            limit,
            v.is_some_and(|v| v <= limit),
            format!(
                "most heap in use at once: Controller::new {} B, with the robot's integrators and the harness's neighbour buffer {} B ({} allocations at start-up, heap {} B)",
                fw.heap_controller, fw.heap_startup, fw.allocations_startup, fw.heap_size
            ),
        ));
    }
    if let Some(limit) = b.step_us {
        let per_step: Vec<(f64, f64)> = fw
            .steps
            .iter()
            .filter_map(|s| Some((fw.instructions(s.ticks_evaluate)?, fw.instructions(s.ticks_advance)?)))
            .collect();
        let worst = per_step
            .iter()
            .map(|(e, a)| e + a)
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
        let v = worst.filter(|_| ran && per_step.len() == n).map(|i| mcu.step_us(i));
        let period_us = 1e6 / d.manifest.rate_hz;
        let detail = match worst {
            Some(w) => format!(
                "the slowest of {n} steps: {:.0} instructions (QEMU -icount) x {} cycles per instruction at {} MHz, {:.0}% of the {:.0} us period at {} Hz; every step (evaluate + advance instructions): {}",
                w,
                mcu.cycles_per_instruction,
                mcu.clock_mhz,
                100.0 * v.unwrap_or(f64::NAN) / period_us,
                period_us,
                d.manifest.rate_hz,
                per_step.iter().map(|(e, a)| format!("{:.0} + {:.0}", e, a)).collect::<Vec<_>>().join(", ")
            ),
            None => "not measured: the firmware reported no timed step or no calibration".into(),
        };
        out.push(Check::new("mcu-step-us", v, limit, v.is_some_and(|v| v <= limit), detail));
    }
    if let Some(limit) = b.loop_allocations {
        let v = ran.then(|| fw.steps.iter().map(|s| s.allocations).sum::<u64>());
        out.push(Check::new(
            "mcu-loop-allocations",
            v,
            limit,
            v.is_some_and(|v| v <= limit),
            format!("heap allocations during the {n} steps, counted by the firmware's global allocator"),
        ));
    }
    out
}
