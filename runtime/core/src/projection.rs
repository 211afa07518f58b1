//! The projected implicit step's linear algebra: the minimiser of `1/2 a^T S a - rhs^T a` over the
//! box `a >= lower`, for a symmetric positive-definite S of dimension m <= [`MAX_BASIS`].
//!
//! Its KKT conditions are the discrete form of the projection of eq. (16)-(17):
//!
//! ```text
//!     a >= lower,   S a - rhs = mu,   mu >= 0,   mu_j (a_j - lower) = 0,
//! ```
//!
//! so on a free entry the implicit equation holds exactly, and a bound entry is held at `lower`
//! only while the step would push it further down (`mu_j > 0`). Clamping the unconstrained solution
//! `S^-1 rhs` satisfies neither half when S is not diagonal: an entry moved up to `lower` changes
//! what the others should be, and an entry the solve pushed below `lower` through its coupling to
//! the others may belong above it.
//!
//! The solve is a primal active-set method (Nocedal & Wright, *Numerical Optimization*, Alg. 16.3,
//! specialised to bounds). It starts from a feasible point with the entries at the bound held
//! there: the clamp of the unconstrained solution ([`solve_lower_bounded_in`]), or a point the
//! caller knows, such as the previous step's solution ([`solve_lower_bounded_from`], the warm start
//! the controller uses: a step whose bound set does not change costs one solve of the free block).
//! Each pass solves the free block alone by Cholesky, with the bound entries held at
//! `lower` (the more entries bound, the smaller the factor); a free entry that the solve takes
//! below `lower` stops the move at the bound and becomes bound; if the move is whole, every bound
//! entry with a negative multiplier is released at once (the current point lies on the larger
//! face, so the next move still lowers the objective). The objective falls strictly with every
//! move and each whole move ends at a face's minimiser, so no set of bound entries comes back and
//! the loop ends. Nothing allocates.

use crate::linalg::{ParamVector, SquareMatrix, MAX_BASIS};

/// The entries held at the bound, one bit per entry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BoundSet(u32);

// One bit per entry of a parameter vector.
const _: () = assert!(MAX_BASIS <= 32);

impl BoundSet {
    /// Whether entry `j` is held at the bound.
    #[inline]
    pub fn contains(self, j: usize) -> bool {
        self.0 & (1 << j) != 0
    }

    /// How many entries are held at the bound.
    #[inline]
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }

    #[inline]
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    #[inline]
    fn insert(&mut self, j: usize) {
        self.0 |= 1 << j;
    }
}

/// The minimiser over the box and how it was found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxSolution {
    /// The minimiser: every entry >= the bound, bound entries exactly at it.
    pub x: ParamVector,
    /// The entries held at the bound.
    pub bound: BoundSet,
    /// Cholesky solves used (1 when the unconstrained solution is feasible).
    pub passes: u32,
}

/// Why a box-constrained solve failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BoxSolveError {
    /// S (or a block of it) has a pivot that is not positive and finite: S is not positive
    /// definite, or S or rhs is not finite.
    #[error("the system is not positive definite (or not finite)")]
    NotPositiveDefinite,
    /// The active-set loop did not settle within its cap of 3 m passes (it cannot, in exact
    /// arithmetic; rounding on a nearly singular S can make it cycle).
    #[error("the active-set solve did not settle within {passes} passes")]
    NoConvergence { passes: u32 },
}

/// The minimiser of `1/2 x^T S x - rhs^T x` subject to `x >= lower` (every entry), for a symmetric
/// positive-definite `system`. See the module docs for the method.
///
/// # Errors
/// [`BoxSolveError::NotPositiveDefinite`] if a Cholesky pivot fails or the solution is not finite;
/// [`BoxSolveError::NoConvergence`] past 3 m passes.
///
/// # Panics
/// If `rhs.len() != system.dim()`.
pub fn solve_lower_bounded(
    system: &SquareMatrix,
    rhs: &ParamVector,
    lower: f64,
) -> Result<BoxSolution, BoxSolveError> {
    solve_lower_bounded_in(system, rhs, lower, &mut SquareMatrix::zeros(system.dim()))
}

/// As [`solve_lower_bounded`], with the Cholesky factors built in `factor` (any dimension; its
/// contents are overwritten), so that a caller stepping many times fills no fresh matrix.
///
/// # Errors
/// As [`solve_lower_bounded`].
///
/// # Panics
/// If `rhs.len() != system.dim()`.
pub fn solve_lower_bounded_in(
    system: &SquareMatrix,
    rhs: &ParamVector,
    lower: f64,
    factor: &mut SquareMatrix,
) -> Result<BoxSolution, BoxSolveError> {
    let m = system.dim();
    assert_eq!(rhs.len(), m, "the right-hand side has {} entries for a {m} x {m} system", rhs.len());
    let mut x = solve_face(system, rhs, lower, BoundSet::default(), factor)?;
    // The clamp: a feasible start, with what it moved held at the bound.
    let mut bound = BoundSet::default();
    for (j, v) in x.as_mut_slice().iter_mut().enumerate() {
        if *v < lower {
            *v = lower;
            bound.insert(j);
        }
    }
    if bound.is_empty() {
        return Ok(BoxSolution { x, bound, passes: 1 });
    }
    descend(system, rhs, lower, Start { x, bound, passes: 1 }, factor)
}

/// As [`solve_lower_bounded_in`], warm-started from a feasible point `start`: the entries of
/// `start` equal to `lower` are the first set held at the bound. A stepper passes the previous
/// step's solution, whose bound entries are exactly `lower`, so that while the set of bound
/// entries does not change a step costs one Cholesky solve of the free block (no full solve, no
/// clamp). The minimiser is the same as from the cold start (the problem is strictly convex); when
/// both end on the same set of bound entries it is the same to the bit, since the last pass of
/// either is the face solve of that set. A `start` with an entry below `lower` or not finite is
/// not feasible and is ignored (the cold start).
///
/// # Errors
/// As [`solve_lower_bounded`].
///
/// # Panics
/// If `rhs.len()` or `start.len()` differs from `system.dim()`.
pub fn solve_lower_bounded_from(
    system: &SquareMatrix,
    rhs: &ParamVector,
    lower: f64,
    start: &ParamVector,
    factor: &mut SquareMatrix,
) -> Result<BoxSolution, BoxSolveError> {
    let m = system.dim();
    assert_eq!(rhs.len(), m, "the right-hand side has {} entries for a {m} x {m} system", rhs.len());
    assert_eq!(start.len(), m, "the start has {} entries for a {m} x {m} system", start.len());
    // `v >= lower` is false for NaN too.
    if !start.as_slice().iter().all(|&v| v >= lower && v.is_finite()) {
        return solve_lower_bounded_in(system, rhs, lower, factor);
    }
    let mut bound = BoundSet::default();
    for (j, &v) in start.as_slice().iter().enumerate() {
        if v == lower {
            bound.insert(j);
        }
    }
    descend(system, rhs, lower, Start { x: *start, bound, passes: 0 }, factor)
}

/// A feasible point on the face of its `bound` entries, and the passes spent reaching it.
struct Start {
    x: ParamVector,
    bound: BoundSet,
    passes: u32,
}

/// The active-set loop (module docs) from a feasible start.
fn descend(
    system: &SquareMatrix,
    rhs: &ParamVector,
    lower: f64,
    start: Start,
    factor: &mut SquareMatrix,
) -> Result<BoxSolution, BoxSolveError> {
    let m = system.dim();
    let Start { mut x, mut bound, mut passes } = start;
    let cap = 3 * m as u32 + 1;
    loop {
        if passes >= cap {
            return Err(BoxSolveError::NoConvergence { passes });
        }
        let target = solve_face(system, rhs, lower, bound, factor)?;
        passes += 1;
        // The longest part of the move from x to target that keeps every free entry feasible.
        let mut step = 1.0;
        let mut blocking = None;
        for j in (0..m).filter(|&j| !bound.contains(j)) {
            let (from, to) = (x.as_slice()[j], target.as_slice()[j]);
            if to < lower {
                let fraction = if from > lower { (from - lower) / (from - to) } else { 0.0 };
                if fraction < step {
                    step = fraction;
                    blocking = Some(j);
                }
            }
        }
        if let Some(b) = blocking {
            for j in (0..m).filter(|&j| !bound.contains(j)) {
                let v = &mut x.as_mut_slice()[j];
                *v = (*v + step * (target.as_slice()[j] - *v)).max(lower);
            }
            x.as_mut_slice()[b] = lower;
            bound.insert(b);
            continue;
        }
        x = target;
        let release = negative_multipliers(system, rhs, &x, bound)?;
        if release.is_empty() {
            return Ok(BoxSolution { x, bound, passes });
        }
        bound.0 &= !release.0;
    }
}

/// The minimiser on the face where the `bound` entries equal `lower`: the free block of
/// `S x = rhs`, with the bound entries moved to the right-hand side, solved by Cholesky in
/// `factor`; the bound entries come out exactly `lower`.
fn solve_face(
    system: &SquareMatrix,
    rhs: &ParamVector,
    lower: f64,
    bound: BoundSet,
    factor: &mut SquareMatrix,
) -> Result<ParamVector, BoxSolveError> {
    let m = system.dim();
    let (mut free, mut held) = ([0usize; MAX_BASIS], [0usize; MAX_BASIS]);
    let (mut n, mut h) = (0, 0);
    for j in 0..m {
        if bound.contains(j) {
            held[h] = j;
            h += 1;
        } else {
            free[n] = j;
            n += 1;
        }
    }
    let (free, held) = (&free[..n], &held[..h]);
    factor.load_block(system, free);
    let mut y = ParamVector::zeros(n);
    for (v, &r) in y.as_mut_slice().iter_mut().zip(free) {
        let row = &system.as_slice()[r * m..(r + 1) * m];
        *v = rhs.as_slice()[r] - held.iter().map(|&c| row[c] * lower).sum::<f64>();
    }
    if !(factor.cholesky_solve_in_place(&mut y) && y.is_finite()) {
        return Err(BoxSolveError::NotPositiveDefinite);
    }
    let mut x = ParamVector::filled(m, lower);
    for (&j, &v) in free.iter().zip(y.as_slice()) {
        x.as_mut_slice()[j] = v;
    }
    Ok(x)
}

/// The bound entries whose multiplier `(S x - rhs)_j` is negative beyond rounding.
/// Rounding: a multiplier that is zero in exact arithmetic comes out at most a few ulps of the
/// terms it is summed from; 64 ulps of their magnitude keeps the loop from chasing it.
/// A multiplier that is not finite means S or rhs is not (rows of bound entries never reach a
/// Cholesky pivot, so this is where a warm start with every entry bound sees them).
fn negative_multipliers(
    system: &SquareMatrix,
    rhs: &ParamVector,
    x: &ParamVector,
    bound: BoundSet,
) -> Result<BoundSet, BoxSolveError> {
    let m = system.dim();
    let mut negative = BoundSet::default();
    for j in (0..m).filter(|&j| bound.contains(j)) {
        let row = &system.as_slice()[j * m..(j + 1) * m];
        let (mut mu, mut magnitude) = (-rhs.as_slice()[j], rhs.as_slice()[j].abs());
        for (s, v) in row.iter().zip(x.as_slice()) {
            mu += s * v;
            magnitude += (s * v).abs();
        }
        if !mu.is_finite() {
            return Err(BoxSolveError::NotPositiveDefinite);
        }
        if mu < -64.0 * f64::EPSILON * magnitude {
            negative.insert(j);
        }
    }
    Ok(negative)
}
