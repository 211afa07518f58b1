//! rehearsal.json's `mcu` ([`McuReport`], typed) and the microcontroller's section of
//! rehearsal.md.

use super::manifest::McuEntry;
use super::mcu_export::Export;
use super::mcu_target::{FirmwareReport, Sections};
use serde::Serialize;
use std::path::PathBuf;

/// rehearsal.json's `mcu`: the firmware, its run and each step. The fields are in alphabetical
/// order, as the file has always had them.
#[derive(Clone, Debug, Serialize)]
pub struct McuReport {
    /// Heap allocations before the steps (`Controller::new` and the harness's buffers).
    pub allocations_startup: u64,
    pub clock_mhz: f64,
    pub cycles_per_instruction: f64,
    pub firmware: PathBuf,
    pub heap: McuHeap,
    /// From the firmware's two calibration loops (`None`: it reported none).
    pub instructions_per_tick: Option<f64>,
    pub machine: String,
    /// Why the run does not count (empty: it does).
    pub problems: Vec<String>,
    /// The QEMU command line.
    pub qemu: String,
    pub robot: u32,
    pub sections: Sections,
    pub stack: McuStack,
    pub steps: Vec<McuStep>,
    pub target: String,
}

/// Heap in use, bytes: its size, after `Controller::new`, after the start-up, at most.
#[derive(Clone, Debug, Serialize)]
pub struct McuHeap {
    pub controller: u64,
    pub peak: u64,
    pub size: u64,
    pub startup: u64,
}

/// The deepest painted stack, bytes: through start-up, and during the steps.
#[derive(Clone, Debug, Serialize)]
pub struct McuStack {
    pub startup: u64,
    pub steps: u64,
}

/// One step on the firmware.
#[derive(Clone, Debug, Serialize)]
pub struct McuStep {
    pub allocations: u64,
    /// Instructions x `cycles_per_instruction` / `clock_mhz`.
    pub estimated_us: Option<f64>,
    /// Every value of the result has the host's bits.
    pub identical: bool,
    pub instructions_advance: Option<f64>,
    pub instructions_evaluate: Option<f64>,
    pub neighbours: u64,
    /// Stack the step used below its caller's frame.
    pub stack_bytes: u64,
    pub step: u64,
}

/// The report of the firmware's run of `export`'s steps.
pub(super) fn report(
    mcu: &McuEntry,
    export: &Export,
    fw: &FirmwareReport,
    sections: &Sections,
    command: &str,
    problems: &[String],
) -> McuReport {
    let steps = fw
        .steps
        .iter()
        .map(|s| {
            let e = fw.instructions(s.ticks_evaluate);
            let a = fw.instructions(s.ticks_advance);
            let host = export.steps.iter().find(|h| h.step == s.step);
            McuStep {
                allocations: s.allocations,
                estimated_us: e.zip(a).map(|(e, a)| mcu.step_us(e + a)),
                identical: host
                    .is_some_and(|h| h.expected.iter().map(|v| v.to_bits()).eq(s.bits.iter().copied())),
                instructions_advance: a.map(f64::round),
                instructions_evaluate: e.map(f64::round),
                neighbours: s.neighbours,
                stack_bytes: s.stack,
                step: s.step,
            }
        })
        .collect();
    McuReport {
        allocations_startup: fw.allocations_startup,
        clock_mhz: mcu.clock_mhz,
        cycles_per_instruction: mcu.cycles_per_instruction,
        firmware: mcu.firmware.clone(),
        heap: McuHeap {
            controller: fw.heap_controller,
            peak: fw.heap_peak,
            size: fw.heap_size,
            startup: fw.heap_startup,
        },
        instructions_per_tick: fw.instructions_per_tick(),
        machine: mcu.machine.clone(),
        problems: problems.to_vec(),
        qemu: command.to_string(),
        robot: export.robot,
        sections: sections.clone(),
        stack: McuStack { startup: fw.stack_startup, steps: fw.stack_total },
        steps,
        target: mcu.target.clone(),
    }
}

/// The MCU section of rehearsal.md: the steps, their instructions, time, stack and bits.
pub fn markdown(report: &McuReport) -> String {
    use std::fmt::Write as _;
    let mut md = String::new();
    // Debug writes the reals as rehearsal.json does (168.0, 1.5).
    let _ = writeln!(
        md,
        "\n## On the microcontroller\n\n`{}` for {} on QEMU's {}, robot {}; time at {:?} MHz and {:?} cycles per instruction (QEMU counts instructions).\n\n| step | neighbours | instructions (evaluate + advance) | estimated us | stack B | allocations | bits |\n|---|---|---|---|---|---|---|",
        report.firmware.display(),
        report.target,
        report.machine,
        report.robot,
        report.clock_mhz,
        report.cycles_per_instruction,
    );
    for s in &report.steps {
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} + {:.0} | {:.0} | {} | {} | {} |",
            s.step,
            s.neighbours,
            s.instructions_evaluate.unwrap_or(f64::NAN),
            s.instructions_advance.unwrap_or(f64::NAN),
            s.estimated_us.unwrap_or(f64::NAN),
            s.stack_bytes,
            s.allocations,
            if s.identical { "identical" } else { "**differ**" }
        );
    }
    for p in &report.problems {
        let _ = writeln!(md, "\nProblem: {p}");
    }
    let _ = writeln!(md, "\nThe firmware's output is in mcu/firmware.txt, its inputs in mcu/inputs.bin.");
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::soak::fields_in_order;

    fn report() -> McuReport {
        McuReport {
            allocations_startup: 13,
            clock_mhz: 168.0,
            cycles_per_instruction: 1.5,
            firmware: PathBuf::from("../robot_node/mcu"),
            heap: McuHeap { controller: 1760, peak: 12_528, size: 16_384, startup: 12_528 },
            instructions_per_tick: Some(5.952),
            machine: "netduinoplus2".into(),
            problems: vec!["QEMU did not finish in 120 s".into()],
            qemu: "qemu-system-arm -M netduinoplus2".into(),
            robot: 2,
            sections: Sections::default(),
            stack: McuStack { startup: 6496, steps: 31_916 },
            steps: vec![McuStep {
                allocations: 0,
                estimated_us: Some(28_333.4),
                identical: true,
                instructions_advance: Some(185_048.0),
                instructions_evaluate: Some(2_989_488.0),
                neighbours: 7,
                stack_bytes: 25_636,
                step: 0,
            }],
            target: "thumbv7em-none-eabihf".into(),
        }
    }

    fn is_sorted(fields: &[String]) -> bool {
        fields.windows(2).all(|w| w[0] < w[1])
    }

    #[test]
    fn the_mcu_report_keeps_its_alphabetical_order() {
        let r = report();
        for fields in [
            fields_in_order(&r),
            fields_in_order(&r.heap),
            fields_in_order(&r.stack),
            fields_in_order(&r.steps[0]),
        ] {
            assert!(is_sorted(&fields), "{fields:?}");
        }
        assert_eq!(fields_in_order(&r).len(), 14);
        assert_eq!(fields_in_order(&r.steps[0]).len(), 8);
    }

    #[test]
    fn the_markdown_shows_each_step_and_every_problem() {
        let md = markdown(&report());
        assert!(
            md.contains("`../robot_node/mcu` for thumbv7em-none-eabihf on QEMU's netduinoplus2, robot 2; time at 168.0 MHz and 1.5 cycles per instruction"),
            "{md}"
        );
        assert!(md.contains("| 0 | 7 | 2989488 + 185048 | 28333 | 25636 | 0 | identical |"), "{md}");
        assert!(md.contains("\nProblem: QEMU did not finish in 120 s\n"), "{md}");
    }
}
