//! The sensor model: phi(p) = K(p)^T a plus optional seeded noise. The simulator and the sensor
//! oracle both measure through [`measure`], so their runs agree bit for bit.

use covey_core::{GaussianBasis, ParamVector, Point};

/// What a measurement depends on besides the position.
#[derive(Clone, Copy, Debug)]
pub struct SensorModel<'a> {
    pub basis: &'a GaussianBasis,
    pub truth: &'a ParamVector,
    /// Standard deviation of additive Gaussian noise (0: exact).
    pub noise: f64,
    pub seed: u64,
}

impl SensorModel<'_> {
    /// phi at `p` as robot `robot` measures it at step `step`. The noise is a pure function of
    /// (seed, robot, step), independent of who asks and in which order.
    pub fn measure(&self, p: Point, robot: u32, step: u64) -> f64 {
        let phi = self.basis.phi(p, self.truth);
        if self.noise == 0.0 {
            return phi;
        }
        phi + self.noise * standard_normal(self.seed, robot, step)
    }
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A standard normal variate from a counter-based hash of (seed, robot, step), by Box-Muller.
fn standard_normal(seed: u64, robot: u32, step: u64) -> f64 {
    let h1 = splitmix64(seed ^ splitmix64(u64::from(robot) ^ splitmix64(step)));
    let h2 = splitmix64(h1);
    let u1 = ((h1 >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
    let u2 = (h2 >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_a_function_of_seed_robot_and_step() {
        assert_eq!(standard_normal(1, 2, 3), standard_normal(1, 2, 3));
        assert_ne!(standard_normal(1, 2, 3), standard_normal(1, 2, 4));
        assert_ne!(standard_normal(1, 2, 3), standard_normal(1, 3, 3));
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|k| standard_normal(7, 0, k)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
    }

    #[test]
    fn zero_noise_measures_phi_exactly() {
        let basis = GaussianBasis::paper();
        let truth = ParamVector::filled(9, 2.0);
        let model = SensorModel { basis: &basis, truth: &truth, noise: 0.0, seed: 3 };
        let p = Point::new(0.2, 0.7);
        assert_eq!(model.measure(p, 4, 9), basis.phi(p, &truth));
    }
}
