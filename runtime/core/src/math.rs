//! Floating-point functions behind one path.
//!
//! Every elementary function comes from the pure-Rust `libm` crate on every target, std or not, so
//! that a step computed on the host and on a microcontroller from the same inputs gives the same
//! bits (the platform's libm differs between targets and versions). `sqrt` is correctly rounded
//! under IEEE 754 either way; `libm` uses the hardware instruction where the target has one. The
//! cost against std's functions on the host is measured in docs/BENCHMARKS.md.

/// The square root (correctly rounded).
#[inline]
pub fn sqrt(x: f64) -> f64 {
    libm::sqrt(x)
}

/// `e^x`.
#[inline]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}

/// `e^x - 1`, accurate for small x (no cancellation).
#[inline]
pub fn expm1(x: f64) -> f64 {
    libm::expm1(x)
}

/// The angle of `(x, y)` in `(-pi, pi]`.
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}

/// The cosine.
#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}

/// The complementary error function, accurate also in the far tail (no `1 - erf` cancellation).
#[inline]
pub fn erfc(x: f64) -> f64 {
    libm::erfc(x)
}

/// The error function.
#[inline]
pub fn erf(x: f64) -> f64 {
    libm::erf(x)
}

/// `ceil` (only needed for small positive counts).
#[inline]
pub fn ceil(x: f64) -> f64 {
    libm::ceil(x)
}
