//! The receiver's checks: a sample reaches a controller only through these.

use crate::samples::*;
use covey_core::{ParamVector, Point, Region, RobotState};

/// Why a received sample was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum Rejection {
    /// The magic number is not [`MAGIC`].
    #[error("the sample's magic number is wrong")]
    BadMagic,
    /// The layout version is not [`LAYOUT_VERSION`].
    #[error("the sample's layout version is unsupported")]
    BadVersion,
    /// The sample claims another robot than the service it arrived on.
    #[error("the sample names another robot than its service")]
    WrongRobot,
    /// The parameter vector has another length than the basis.
    #[error("the sample's parameter vector has the wrong length")]
    WrongBasisLength,
    /// A position or estimate entry is NaN or infinite.
    #[error("the sample holds a non-finite number")]
    NonFinite,
    /// The position is outside Q.
    #[error("the sample's position is outside the region")]
    OutsideRegion,
}

impl RobotStateSample {
    /// The state in this sample, if it passes every check for a sample that arrived on robot
    /// `expected_robot`'s service, in `region`, for a basis of `basis_len` functions
    /// ([`RobotStateSample::check`], then the state copied out).
    ///
    /// Inlined, so that the state is built where the caller keeps it: the copy of a returned
    /// state cost as much as the checks themselves cross-process (docs/BENCHMARKS.md).
    ///
    /// # Errors
    /// The first check that fails.
    #[inline]
    pub fn to_state(
        &self,
        expected_robot: u32,
        region: &Region,
        basis_len: usize,
    ) -> Result<RobotState, Rejection> {
        self.check(expected_robot, region, basis_len)?;
        Ok(RobotState {
            position: Point::new(self.position[0], self.position[1]),
            estimate: ParamVector::from_slice(&self.estimate[..basis_len]),
        })
    }

    /// Every check of [`RobotStateSample::to_state`], in its order, without building the state.
    ///
    /// The finiteness of the position and the used estimate entries is one pass over the fixed
    /// array without a branch per entry, before any state is built.
    ///
    /// # Errors
    /// The first check that fails.
    #[inline]
    pub fn check(&self, expected_robot: u32, region: &Region, basis_len: usize) -> Result<(), Rejection> {
        if self.magic != MAGIC {
            return Err(Rejection::BadMagic);
        }
        if self.version != LAYOUT_VERSION {
            return Err(Rejection::BadVersion);
        }
        if self.robot_id != expected_robot {
            return Err(Rejection::WrongRobot);
        }
        if self.basis_len as usize != basis_len || basis_len > MAX_BASIS {
            return Err(Rejection::WrongBasisLength);
        }
        let mut finite = self.position[0].is_finite() & self.position[1].is_finite();
        for (k, v) in self.estimate.iter().enumerate() {
            finite &= (k >= basis_len) | v.is_finite();
        }
        if !finite {
            return Err(Rejection::NonFinite);
        }
        if !region.contains(Point::new(self.position[0], self.position[1])) {
            return Err(Rejection::OutsideRegion);
        }
        Ok(())
    }

    /// Fills the content from a state.
    pub fn set_state(&mut self, state: &RobotState) {
        self.position = [state.position.x, state.position.y];
        self.estimate = [0.0; MAX_BASIS];
        self.estimate[..state.estimate.len()].copy_from_slice(state.estimate.as_slice());
        self.basis_len = state.estimate.len() as u32;
    }
}

impl MeasurementRequest {
    /// The status the oracle answers this request with in `region` for a run of `robots` robots.
    pub fn check(&self, region: &Region, robots: usize) -> MeasurementStatus {
        if self.magic != MAGIC || self.version != LAYOUT_VERSION {
            return MeasurementStatus::BadHeader;
        }
        if self.robot_id as usize >= robots {
            return MeasurementStatus::UnknownRobot;
        }
        let p = Point::new(self.position[0], self.position[1]);
        if !p.is_finite() {
            return MeasurementStatus::NonFinite;
        }
        if !region.contains(p) {
            return MeasurementStatus::OutsideRegion;
        }
        MeasurementStatus::Ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> RobotStateSample {
        let mut s = RobotStateSample::new(3, 9);
        s.set_state(&RobotState { position: Point::new(0.5, 0.5), estimate: ParamVector::filled(9, 0.1) });
        s
    }

    #[test]
    fn a_good_sample_passes() {
        let r = Region::unit_square();
        let st = good().to_state(3, &r, 9).unwrap();
        assert_eq!(st.position, Point::new(0.5, 0.5));
        assert_eq!(st.estimate.as_slice(), &[0.1; 9]);
        assert_eq!(good().check(3, &r, 9), Ok(()));
    }

    #[test]
    fn entries_past_the_basis_are_not_checked_and_the_last_used_one_is() {
        let r = Region::unit_square();
        let mut s = good();
        s.estimate[9] = f64::NAN;
        s.estimate[MAX_BASIS - 1] = f64::INFINITY;
        assert!(s.to_state(3, &r, 9).is_ok(), "only the basis's 9 entries are the estimate");
        s.estimate[8] = f64::NEG_INFINITY;
        assert_eq!(s.to_state(3, &r, 9), Err(Rejection::NonFinite));
        let mut s = good();
        s.position[1] = f64::NAN;
        assert_eq!(s.check(3, &r, 9), Err(Rejection::NonFinite));
    }

    #[test]
    fn every_bad_sample_is_rejected_with_its_reason() {
        let r = Region::unit_square();
        type Edit = fn(&mut RobotStateSample);
        let cases: [(Edit, u32, Rejection); 7] = [
            (|s| s.magic = 7, 3, Rejection::BadMagic),
            (|s| s.version = 99, 3, Rejection::BadVersion),
            (|_| {}, 4, Rejection::WrongRobot),
            (|s| s.basis_len = 8, 3, Rejection::WrongBasisLength),
            (|s| s.position[0] = f64::NAN, 3, Rejection::NonFinite),
            (|s| s.estimate[2] = f64::INFINITY, 3, Rejection::NonFinite),
            (|s| s.position = [1.5, 0.5], 3, Rejection::OutsideRegion),
        ];
        for (edit, expected_robot, why) in cases {
            let mut s = good();
            edit(&mut s);
            assert_eq!(s.to_state(expected_robot, &r, 9), Err(why));
            assert_eq!(s.check(expected_robot, &r, 9), Err(why));
        }
    }

    #[test]
    fn oracle_requests_are_checked() {
        let r = Region::unit_square();
        assert_eq!(MeasurementRequest::new(0, 0, [0.5, 0.5]).check(&r, 20), MeasurementStatus::Ok);
        assert_eq!(
            MeasurementRequest::new(0, 0, [f64::NAN, 0.5]).check(&r, 20),
            MeasurementStatus::NonFinite
        );
        assert_eq!(MeasurementRequest::new(0, 0, [2.0, 0.5]).check(&r, 20), MeasurementStatus::OutsideRegion);
        assert_eq!(MeasurementRequest::new(20, 0, [0.5, 0.5]).check(&r, 20), MeasurementStatus::UnknownRobot);
        let mut bad = MeasurementRequest::new(0, 0, [0.5, 0.5]);
        bad.magic = 0;
        assert_eq!(bad.check(&r, 20), MeasurementStatus::BadHeader);
    }
}
