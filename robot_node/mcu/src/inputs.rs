//! The inputs file: robot steps exported from a host run, read in place from flash.
//!
//! Little-endian, written by `covey_runtime::rehearse::mcu` (which documents it as the writer):
//!
//! ```text
//! header   b"CVYMCU01", u32 m, u32 steps, u32 max_neighbours, u32 0
//! a step   u64 step, f64 t, u32 robot, u32 neighbours, f64 measurement,
//!          f64 x, f64 y, f64 estimate[m], f64 lambda_matrix[m * m], f64 lambda_vector[m],
//!          per neighbour: u32 id, u32 0, f64 x, f64 y, f64 estimate[m]
//! ```

use covey_core::{Adaptation, NeighbourState, ParamVector, Point, RobotState, MAX_BASIS};

/// covey-core's float. The file always holds f64; an f32 build of the core (see f32/) reads them
/// rounded to f32, with this line changed.
pub type Real = f64;

pub const MAGIC: &[u8; 8] = b"CVYMCU01";

/// Why the inputs cannot be read (the file is written by the host, so this is a build mix-up).
#[derive(Debug)]
pub enum InputError {
    Magic,
    Truncated,
    Dimension(usize),
    TooManyNeighbours(usize),
}

impl core::fmt::Display for InputError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            InputError::Magic => f.write_str("the inputs file does not start with CVYMCU01"),
            InputError::Truncated => f.write_str("the inputs file ends inside a step"),
            InputError::Dimension(m) => write!(f, "the inputs have {m} basis functions, more than MAX_BASIS"),
            InputError::TooManyNeighbours(n) => {
                write!(f, "a step has {n} neighbours, more than the header says")
            }
        }
    }
}

/// One exported step: what the robot had before stepping (its integrators and neighbours are
/// read into the caller's buffers).
pub struct StepInput {
    pub step: u64,
    pub t: Real,
    pub robot: u32,
    pub measurement: Real,
    pub own: RobotState,
}

/// A cursor over the file.
pub struct Reader<'a> {
    bytes: &'a [u8],
    pub m: usize,
    pub steps: usize,
    pub max_neighbours: usize,
}

impl<'a> Reader<'a> {
    pub fn new(bytes: &'a [u8]) -> Result<Self, InputError> {
        if bytes.len() < 24 || &bytes[..8] != MAGIC {
            return Err(InputError::Magic);
        }
        let mut r = Reader { bytes: &bytes[8..], m: 0, steps: 0, max_neighbours: 0 };
        r.m = r.u32()? as usize;
        r.steps = r.u32()? as usize;
        r.max_neighbours = r.u32()? as usize;
        r.u32()?;
        if r.m > MAX_BASIS {
            return Err(InputError::Dimension(r.m));
        }
        Ok(r)
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], InputError> {
        let (head, rest) = self.bytes.split_at_checked(N).ok_or(InputError::Truncated)?;
        self.bytes = rest;
        let mut out = [0u8; N];
        out.copy_from_slice(head);
        Ok(out)
    }

    fn u32(&mut self) -> Result<u32, InputError> {
        self.take::<4>().map(u32::from_le_bytes)
    }

    fn u64(&mut self) -> Result<u64, InputError> {
        self.take::<8>().map(u64::from_le_bytes)
    }

    #[allow(clippy::unnecessary_cast)]
    fn real(&mut self) -> Result<Real, InputError> {
        self.take::<8>().map(|b| f64::from_le_bytes(b) as Real)
    }

    fn fill(&mut self, out: &mut [Real]) -> Result<(), InputError> {
        for v in out {
            *v = self.real()?;
        }
        Ok(())
    }

    fn state(&mut self) -> Result<RobotState, InputError> {
        let position = Point::new(self.real()?, self.real()?);
        let mut estimate = ParamVector::zeros(self.m);
        self.fill(estimate.as_mut_slice())?;
        Ok(RobotState { position, estimate })
    }

    /// The next step; its integrators go into `adaptation` (of dimension m) and its neighbours
    /// into `neighbours` (cleared first, never grown past the header's maximum, so nothing
    /// allocates once it has that capacity).
    pub fn step(
        &mut self,
        adaptation: &mut Adaptation,
        neighbours: &mut alloc::vec::Vec<NeighbourState>,
    ) -> Result<StepInput, InputError> {
        let step = self.u64()?;
        let t = self.real()?;
        let robot = self.u32()?;
        let n = self.u32()? as usize;
        if n > self.max_neighbours {
            return Err(InputError::TooManyNeighbours(n));
        }
        let measurement = self.real()?;
        let own = self.state()?;
        self.fill(adaptation.lambda_matrix.as_mut_slice())?;
        self.fill(adaptation.lambda_vector.as_mut_slice())?;
        neighbours.clear();
        for _ in 0..n {
            let id = self.u32()?;
            self.u32()?;
            let state = self.state()?;
            neighbours.push(NeighbourState { id, state });
        }
        Ok(StepInput { step, t, robot, measurement, own })
    }
}

/// FNV-1a of the file, printed so that the host can tell that the firmware ran its inputs.
pub fn digest(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}
