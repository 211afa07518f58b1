//! covey's robot step on a Cortex-M4F: the paper's consensus controller (covey-core without std,
//! exact integrals) runs [`Controller::evaluate`] and [`Controller::advance`] on robot steps
//! exported from a host run, and prints over semihosting, per step, the result's f64 bits in hex,
//! the SysTick ticks it took, the allocations it made and the stack it used. Exits 0 when every
//! step ran, 1 otherwise. The host (`covey rehearse`, see docs/REHEARSAL.md) compares the bits with
//! its own computation of the same steps.

#![no_std]
#![no_main]

extern crate alloc;

mod inputs;
mod probes;

use alloc::boxed::Box;
use alloc::vec::Vec;
use core::fmt::Write as _;
use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hio};
use covey_core::{
    Adaptation, CellEvaluation, Controller, ControllerParams, GaussianBasis, IntegrationMethod,
    NeighbourState, Region, RobotState, StepError, StepOutput,
};
use inputs::Real;
use probes::HEAP;

/// Written by the host (the build script copies the file named by COVEY_MCU_INPUTS).
static INPUTS: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/inputs.bin"));

/// Loop sizes of the clock calibration (instructions: twice these).
const CALIBRATION: [u32; 2] = [20_000, 220_000];

struct Out(hio::HostStream);

impl Out {
    /// Values as the bits of their f64 (an f32 build prints its values widened).
    #[allow(clippy::unnecessary_cast)]
    fn reals(&mut self, values: &[Real]) {
        for v in values {
            let _ = write!(self.0, " {:016x}", (*v as f64).to_bits());
        }
    }
}

fn fail(out: &mut Out, what: core::fmt::Arguments<'_>) -> ! {
    let _ = writeln!(out.0, "error {what}");
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}

struct Timed {
    eval: CellEvaluation,
    step: StepOutput,
    ticks_evaluate: u64,
    ticks_advance: u64,
}

/// One robot step, timed in two halves. Not inlined, so that its stack frame is its own.
#[inline(never)]
fn step(
    ctl: &mut Controller,
    id: u32,
    t: Real,
    own: &RobotState,
    adaptation: &mut Adaptation,
    neighbours: &[NeighbourState],
    measurement: Real,
) -> Result<Timed, StepError> {
    let t0 = probes::ticks();
    let eval = ctl.evaluate(id, own, neighbours)?;
    let t1 = probes::ticks();
    let step = ctl.advance(id, t, own, &eval, adaptation, neighbours, measurement)?;
    let t2 = probes::ticks();
    Ok(Timed { eval, step, ticks_evaluate: t1 - t0, ticks_advance: t2 - t1 })
}

#[entry]
fn main() -> ! {
    HEAP.init();
    probes::paint_stack();
    let mut out = match hio::hstdout() {
        Ok(s) => Out(s),
        Err(()) => {
            debug::exit(debug::EXIT_FAILURE);
            loop {
                cortex_m::asm::bkpt();
            }
        }
    };
    let Some(core) = cortex_m::Peripherals::take() else { fail(&mut out, format_args!("no peripherals")) };
    probes::start_clock(core.SYST);

    let mut reader = match inputs::Reader::new(INPUTS) {
        Ok(r) => r,
        Err(e) => fail(&mut out, format_args!("{e}")),
    };
    let m = reader.m;
    let _ = writeln!(
        out.0,
        "covey-mcu inputs {:016x} steps {} m {} heap-size {}",
        inputs::digest(INPUTS),
        reader.steps,
        m,
        probes::HEAP_SIZE
    );
    let cal: [u64; 2] = CALIBRATION.map(probes::calibrate);
    let _ =
        writeln!(out.0, "calibration {} {} {} {}", 2 * CALIBRATION[0], cal[0], 2 * CALIBRATION[1], cal[1]);

    // Start-up: everything covey-core allocates, it allocates here.
    let basis = GaussianBasis::paper();
    if basis.len() != m {
        fail(&mut out, format_args!("the inputs have m = {m}, the paper's basis {}", basis.len()));
    }
    let params = ControllerParams::paper_consensus(m);
    let mut ctl = match Controller::new(Region::unit_square(), basis, params, IntegrationMethod::Exact) {
        Ok(c) => c,
        Err(e) => fail(&mut out, format_args!("Controller::new: {e}")),
    };
    ctl.reserve_neighbours(reader.max_neighbours);
    let controller_heap = HEAP.in_use();
    let startup_stack = probes::stack_top() - probes::deepest();
    let mut neighbours: Vec<NeighbourState> = Vec::with_capacity(reader.max_neighbours);
    // A robot keeps its integrators (an m x m matrix at MAX_BASIS capacity: 8 KiB) for its whole
    // life: here on the heap, allocated once, so that they are not counted as stack.
    let mut adaptation = Box::new(Adaptation::new(m));
    let _ = writeln!(
        out.0,
        "start-up heap-controller {} heap-total {} allocations {} stack-total {}",
        controller_heap,
        HEAP.in_use(),
        HEAP.allocations(),
        startup_stack
    );
    let mut deepest_total = 0;

    for _ in 0..reader.steps {
        let input = match reader.step(&mut adaptation, &mut neighbours) {
            Ok(i) => i,
            Err(e) => fail(&mut out, format_args!("{e}")),
        };
        probes::paint_stack();
        let sp = probes::sp();
        let allocations = HEAP.allocations();
        let r =
            step(&mut ctl, input.robot, input.t, &input.own, &mut adaptation, &neighbours, input.measurement);
        let allocations = HEAP.allocations() - allocations;
        let deepest = probes::deepest();
        let stack = sp - deepest;
        deepest_total = deepest_total.max(probes::stack_top() - deepest);
        let r = match r {
            Ok(r) => r,
            Err(e) => fail(&mut out, format_args!("step {}: {e}", input.step)),
        };
        let _ = writeln!(
            out.0,
            "step {} neighbours {} ticks-evaluate {} ticks-advance {} allocations {} stack {}",
            input.step,
            neighbours.len(),
            r.ticks_evaluate,
            r.ticks_advance,
            allocations,
            stack
        );
        let _ = write!(out.0, "bits {}", input.step);
        let (next, control, eval) = (&r.step.next, r.step.control, &r.eval);
        out.reals(&[next.position.x, next.position.y]);
        out.reals(next.estimate.as_slice());
        out.reals(&[
            control.x,
            control.y,
            eval.estimated_mass,
            eval.estimated_offset.x,
            eval.estimated_offset.y,
        ]);
        out.reals(adaptation.lambda_matrix.as_slice());
        out.reals(adaptation.lambda_vector.as_slice());
        let _ = writeln!(out.0);
    }
    let _ = writeln!(
        out.0,
        "done heap-peak {} stack-total {} allocations {}",
        HEAP.peak(),
        deepest_total,
        HEAP.allocations()
    );
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::bkpt();
    }
}

#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    if let Ok(mut s) = hio::hstdout() {
        let _ = writeln!(s, "error hard fault at pc {:#010x}", frame.pc());
    }
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    if let Ok(mut s) = hio::hstdout() {
        let _ = writeln!(s, "error panic: {info}");
    }
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}
