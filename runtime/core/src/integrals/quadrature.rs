use crate::math;

/// The largest Gauss-Legendre order kept in a fixed [`Rule`].
pub(crate) const MAX_ORDER: usize = 64;

/// A Gauss-Legendre rule on [0, 1].
#[derive(Clone, Debug)]
pub(crate) struct Rule {
    pub len: usize,
    pub nodes: [f64; MAX_ORDER],
    pub weights: [f64; MAX_ORDER],
}

impl Rule {
    pub fn new(order: usize) -> Self {
        assert!((1..=MAX_ORDER).contains(&order), "Gauss-Legendre order {order} out of 1..={MAX_ORDER}");
        let mut r = Rule { len: order, nodes: [0.0; MAX_ORDER], weights: [0.0; MAX_ORDER] };
        gauss_legendre(&mut r.nodes[..order], &mut r.weights[..order]);
        r
    }

    pub fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.nodes[..self.len].iter().copied().zip(self.weights[..self.len].iter().copied())
    }
}

/// Fills `nodes` and `weights` with the Gauss-Legendre rule of order `nodes.len()` on [0, 1]
/// (Newton's method on the Legendre polynomial, from the Chebyshev-like initial guesses).
///
/// # Panics
/// If the two slices differ in length.
pub fn gauss_legendre(nodes: &mut [f64], weights: &mut [f64]) {
    assert_eq!(nodes.len(), weights.len(), "nodes and weights differ in length");
    let n = nodes.len();
    for i in 0..n {
        let mut x = math::cos(core::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5));
        let mut derivative = 1.0;
        for _ in 0..100 {
            // Legendre recurrence for P_n(x) and P_{n-1}(x).
            let (mut p0, mut p1) = (1.0, x);
            if n == 1 {
                p1 = x;
                p0 = 1.0;
            } else {
                for k in 2..=n {
                    let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                    p0 = p1;
                    p1 = p2;
                }
            }
            // p1 = P_n, p0 = P_{n-1}.
            derivative = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / derivative;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        // Map from [-1, 1] to [0, 1].
        nodes[i] = 0.5 * (1.0 - x);
        weights[i] = 1.0 / ((1.0 - x * x) * derivative * derivative);
    }
}
