//! Floating-point functions behind one path.
//!
//! With the `std` feature the elementary functions come from std (the platform's libm); without it,
//! from the pure-Rust `libm` crate, so that the core builds with `no_std`. `erf`/`erfc` always come
//! from `libm`: std has no stable error function.

#[cfg(feature = "std")]
mod imp {
    #[inline]
    pub fn sqrt(x: f64) -> f64 {
        x.sqrt()
    }
    #[inline]
    pub fn exp(x: f64) -> f64 {
        x.exp()
    }
    #[inline]
    pub fn atan2(y: f64, x: f64) -> f64 {
        y.atan2(x)
    }
    #[inline]
    pub fn cos(x: f64) -> f64 {
        x.cos()
    }
}

#[cfg(not(feature = "std"))]
mod imp {
    #[inline]
    pub fn sqrt(x: f64) -> f64 {
        libm::sqrt(x)
    }
    #[inline]
    pub fn exp(x: f64) -> f64 {
        libm::exp(x)
    }
    #[inline]
    pub fn atan2(y: f64, x: f64) -> f64 {
        libm::atan2(y, x)
    }
    #[inline]
    pub fn cos(x: f64) -> f64 {
        libm::cos(x)
    }
}

pub use imp::{atan2, cos, exp, sqrt};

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

/// `ceil` without std (only needed for small positive counts).
#[inline]
pub fn ceil(x: f64) -> f64 {
    libm::ceil(x)
}
