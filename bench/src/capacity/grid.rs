//! The pure parts of the capacity sweep: the budget and a cell's verdict against it, the order
//! the cells run in and the stopping rule, the largest robots x rate product that holds, and the
//! figure's layout. No process, no clock: unit-tested on fixed figures.

use covey_node::check::Check;
use serde::Serialize;

/// What a cell must hold to pass.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Budget {
    /// Deadline misses (wake-ups later than a period) over robot ticks.
    pub max_miss_ratio: f64,
    /// Wake-up lateness p99 over the period.
    pub max_lateness_p99_of_period: f64,
    /// Samples lost on the robots' links (gaps in the publishers' sequence numbers).
    pub max_samples_lost: u64,
    /// Steps that ran without the oracle's answer over steps.
    pub max_unmeasured_ratio: f64,
}

impl Default for Budget {
    /// The budget: misses <= 0.1%, lateness p99 <= 20% of the period, no sample lost,
    /// steps without a measurement <= 0.1%.
    fn default() -> Self {
        Budget {
            max_miss_ratio: 0.001,
            max_lateness_p99_of_period: 0.2,
            max_samples_lost: 0,
            max_unmeasured_ratio: 0.001,
        }
    }
}

/// The figures of one cell the budget judges.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Judged {
    pub robot_ticks: u64,
    pub deadline_misses: u64,
    pub lateness_p99_ns: u64,
    pub samples_lost: u64,
    pub steps: u64,
    pub steps_without_measurement: u64,
}

/// `part / whole`, 0 for an empty whole.
pub fn ratio(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        part as f64 / whole as f64
    }
}

impl Budget {
    /// The four checks of a cell at period `period_ns`, in the budget's order. A cell whose
    /// robots ticked nothing fails every ratio (nothing was shown to hold).
    pub fn checks(&self, j: &Judged, period_ns: u64) -> Vec<Check> {
        let ran = j.robot_ticks > 0 && j.steps > 0;
        let misses = ratio(j.deadline_misses, j.robot_ticks);
        let lateness = j.lateness_p99_ns as f64 / period_ns.max(1) as f64;
        let unmeasured = ratio(j.steps_without_measurement, j.steps);
        vec![
            Check::new(
                "deadline misses",
                misses,
                self.max_miss_ratio,
                ran && misses <= self.max_miss_ratio,
                format!("{} of {} robot ticks woke later than a period", j.deadline_misses, j.robot_ticks),
            ),
            Check::new(
                "lateness p99 / period",
                lateness,
                self.max_lateness_p99_of_period,
                ran && lateness <= self.max_lateness_p99_of_period,
                format!(
                    "p99 {:.3} ms of a {:.3} ms period, every robot's wake-ups pooled",
                    j.lateness_p99_ns as f64 / 1e6,
                    period_ns as f64 / 1e6
                ),
            ),
            Check::new(
                "samples lost",
                j.samples_lost,
                self.max_samples_lost,
                ran && j.samples_lost <= self.max_samples_lost,
                "gaps in the neighbours' sequence numbers, summed over robots",
            ),
            Check::new(
                "steps without measurement",
                unmeasured,
                self.max_unmeasured_ratio,
                ran && unmeasured <= self.max_unmeasured_ratio,
                format!(
                    "{} of {} steps ran without the oracle's answer in time",
                    j.steps_without_measurement, j.steps
                ),
            ),
        ]
    }

    /// Each limit is a finite number, and the ratios at most 1; the first that is not, as a
    /// sentence.
    pub fn validate(&self) -> Result<(), String> {
        for (flag, v, max) in [
            ("--max-miss-pct", self.max_miss_ratio, 1.0),
            ("--max-lateness-pct", self.max_lateness_p99_of_period, f64::MAX),
            ("--max-unmeasured-pct", self.max_unmeasured_ratio, 1.0),
        ] {
            if !v.is_finite() || v < 0.0 || v > max {
                let shown = v * 100.0;
                return Err(if max == 1.0 {
                    format!("{flag}: {shown} is not a percentage from 0 to 100")
                } else {
                    format!("{flag}: {shown} is not a non-negative percentage")
                });
            }
        }
        Ok(())
    }
}

/// Where a cell of the grid stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Every check of the budget held.
    Holds,
    /// A check failed, or the swarm did not start or a process failed.
    Fails,
    /// Not run: its row had already failed at a lower rate.
    Skipped,
    /// Not judged: the sweep was stopped (Ctrl-C) during it or before it.
    Interrupted,
}

impl Verdict {
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::Fails => "FAILS",
            Verdict::Skipped => "skipped",
            Verdict::Interrupted => "interrupted",
        }
    }
}

/// The cells in the order they run: row by row (robots ascending), each row's rates ascending, so
/// that a row can stop at its first failure (a higher rate asks more of every process).
pub fn order(robots: &[usize], rates_hz: &[f64]) -> Vec<(usize, usize)> {
    (0..robots.len()).flat_map(|r| (0..rates_hz.len()).map(move |c| (r, c))).collect()
}

/// The verdicts of a grid, rows by robots, columns by rate (both in the given order).
#[derive(Clone, Debug, PartialEq)]
pub struct Verdicts {
    pub cells: Vec<Vec<Option<Verdict>>>,
}

impl Verdicts {
    pub fn new(rows: usize, columns: usize) -> Self {
        Verdicts { cells: vec![vec![None; columns]; rows] }
    }

    /// The stopping rule: a cell runs unless a cell to its left (a lower rate, same robots)
    /// failed or the sweep was interrupted.
    pub fn should_run(&self, row: usize, column: usize) -> bool {
        let row_cells = &self.cells[row];
        !row_cells[..column].contains(&Some(Verdict::Fails))
            && !self.cells.iter().flatten().any(|v| *v == Some(Verdict::Interrupted))
    }

    pub fn set(&mut self, row: usize, column: usize, v: Verdict) {
        self.cells[row][column] = Some(v);
    }

    /// Every cell not run gets its verdict: skipped, or interrupted when the sweep was.
    pub fn close(&mut self) {
        let interrupted = self.cells.iter().flatten().any(|v| *v == Some(Verdict::Interrupted));
        for v in self.cells.iter_mut().flatten() {
            if v.is_none() {
                *v = Some(if interrupted { Verdict::Interrupted } else { Verdict::Skipped });
            }
        }
    }
}

/// The holding cell with the largest robots x rate product (ties: more robots), as
/// (robots, rate in Hz).
pub fn largest_holding(cells: &[(usize, f64, Verdict)]) -> Option<(usize, f64)> {
    cells
        .iter()
        .filter(|(_, _, v)| *v == Verdict::Holds)
        .max_by(|a, b| (a.0 as f64 * a.1).total_cmp(&(b.0 as f64 * b.1)).then(a.0.cmp(&b.0)))
        .map(|&(n, hz, _)| (n, hz))
}

/// A rectangle in pixels: left, top, right, bottom (exclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    pub left: i32,
    pub top: i32,
    pub right: i32,
    pub bottom: i32,
}

/// The figure's grid: `rows` robot counts (the first, fewest robots, at the bottom) by `columns`
/// rates (lowest on the left), filling the plot area inside `margin` = (left, top, right,
/// bottom) of a `width` x `height` picture, with `gap` pixels between cells.
pub fn layout(
    rows: usize,
    columns: usize,
    (width, height): (u32, u32),
    (left, top, right, bottom): (u32, u32, u32, u32),
    gap: u32,
) -> Vec<Vec<Rect>> {
    let plot_w = width.saturating_sub(left + right) as i32;
    let plot_h = height.saturating_sub(top + bottom) as i32;
    let (cols, rws) = (columns.max(1) as i32, rows.max(1) as i32);
    let (cw, ch) = (plot_w / cols, plot_h / rws);
    let g = gap as i32;
    (0..rows as i32)
        .map(|r| {
            // Row 0 (fewest robots) at the bottom.
            let top_y = top as i32 + (rws - 1 - r) * ch;
            (0..columns as i32)
                .map(|c| {
                    let x = left as i32 + c * cw;
                    Rect {
                        left: x + g / 2,
                        top: top_y + g / 2,
                        right: x + cw - g / 2,
                        bottom: top_y + ch - g / 2,
                    }
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn judged() -> Judged {
        Judged {
            robot_ticks: 100_000,
            deadline_misses: 100,
            lateness_p99_ns: 10_000_000,
            samples_lost: 0,
            steps: 100_000,
            steps_without_measurement: 100,
        }
    }

    #[test]
    fn a_cell_on_every_limit_holds_and_one_past_any_limit_fails_that_check() {
        let b = Budget::default();
        // 50 ms period: p99 10 ms is exactly 20%; 100 of 100,000 is exactly 0.1%.
        let checks = b.checks(&judged(), 50_000_000);
        let names: Vec<&str> = checks.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(
            names,
            ["deadline misses", "lateness p99 / period", "samples lost", "steps without measurement"]
        );
        assert!(checks.iter().all(|c| c.ok), "{checks:?}");
        assert_eq!(checks[1].measured.as_f64(), Some(0.2));
        let failing = |j: Judged, period: u64| -> Vec<String> {
            b.checks(&j, period).into_iter().filter(|c| !c.ok).map(|c| c.name).collect()
        };
        assert_eq!(failing(Judged { deadline_misses: 101, ..judged() }, 50_000_000), ["deadline misses"]);
        assert_eq!(failing(judged(), 49_000_000), ["lateness p99 / period"]);
        assert_eq!(failing(Judged { samples_lost: 1, ..judged() }, 50_000_000), ["samples lost"]);
        assert_eq!(
            failing(Judged { steps_without_measurement: 101, ..judged() }, 50_000_000),
            ["steps without measurement"]
        );
        let lax = Budget { max_samples_lost: 5, ..b };
        assert!(lax.checks(&Judged { samples_lost: 5, ..judged() }, 50_000_000).iter().all(|c| c.ok));
    }

    #[test]
    fn a_cell_that_ticked_nothing_fails_rather_than_holds_on_empty_ratios() {
        let checks = Budget::default().checks(&Judged::default(), 10_000_000);
        assert!(checks.iter().all(|c| !c.ok), "{checks:?}");
        assert_eq!(ratio(3, 0), 0.0);
    }

    #[test]
    fn limits_must_be_percentages() {
        assert_eq!(Budget::default().validate(), Ok(()));
        let e = Budget { max_miss_ratio: 1.5, ..Budget::default() }.validate().unwrap_err();
        assert_eq!(e, "--max-miss-pct: 150 is not a percentage from 0 to 100");
        let e = Budget { max_lateness_p99_of_period: -0.1, ..Budget::default() }.validate().unwrap_err();
        assert!(e.starts_with("--max-lateness-pct: "), "{e}");
        assert!(Budget { max_lateness_p99_of_period: 3.0, ..Budget::default() }.validate().is_ok());
        assert!(Budget { max_unmeasured_ratio: f64::NAN, ..Budget::default() }.validate().is_err());
    }

    #[test]
    fn cells_run_row_by_row_and_a_row_stops_at_its_first_failure() {
        assert_eq!(order(&[20, 50], &[10.0, 20.0, 50.0]), [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]);
        let mut v = Verdicts::new(2, 3);
        assert!(v.should_run(0, 0));
        v.set(0, 0, Verdict::Holds);
        v.set(0, 1, Verdict::Fails);
        assert!(!v.should_run(0, 2), "after a failure the row stops");
        assert!(v.should_run(1, 0) && v.should_run(1, 1), "the next row starts again");
        v.set(1, 0, Verdict::Holds);
        v.set(1, 1, Verdict::Holds);
        v.close();
        assert_eq!(
            v.cells,
            [
                [Some(Verdict::Holds), Some(Verdict::Fails), Some(Verdict::Skipped)],
                [Some(Verdict::Holds), Some(Verdict::Holds), Some(Verdict::Skipped)]
            ]
        );
    }

    #[test]
    fn an_interrupted_cell_stops_the_sweep_and_marks_the_rest() {
        let mut v = Verdicts::new(2, 2);
        v.set(0, 0, Verdict::Holds);
        v.set(0, 1, Verdict::Interrupted);
        assert!(!v.should_run(1, 0));
        v.close();
        assert_eq!(v.cells[1], [Some(Verdict::Interrupted), Some(Verdict::Interrupted)]);
        assert_eq!(v.cells[0][0], Some(Verdict::Holds));
    }

    #[test]
    fn the_largest_product_is_over_holding_cells_only_and_ties_go_to_more_robots() {
        let cells = [
            (20, 100.0, Verdict::Holds),
            (100, 20.0, Verdict::Holds),
            (200, 50.0, Verdict::Fails),
            (50, 20.0, Verdict::Holds),
            (1000, 10.0, Verdict::Skipped),
        ];
        assert_eq!(largest_holding(&cells), Some((100, 20.0)), "2,000 ties 2,000: more robots");
        assert_eq!(largest_holding(&cells[2..3]), None);
        assert_eq!(largest_holding(&[]), None);
    }

    #[test]
    fn the_grid_fills_the_plot_area_fewest_robots_at_the_bottom() {
        let g = layout(2, 3, (400, 300), (100, 20, 0, 80), 4);
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].len(), 3);
        // Plot area 300 x 200: cells 100 x 100; row 0 is the lower one.
        assert_eq!(g[0][0], Rect { left: 102, top: 122, right: 198, bottom: 218 });
        assert_eq!(g[1][0], Rect { left: 102, top: 22, right: 198, bottom: 118 });
        assert_eq!(g[1][2], Rect { left: 302, top: 22, right: 398, bottom: 118 });
        for row in &g {
            for r in row {
                assert!(r.left < r.right && r.top < r.bottom && r.right <= 400 && r.bottom <= 300, "{r:?}");
            }
        }
    }
}
