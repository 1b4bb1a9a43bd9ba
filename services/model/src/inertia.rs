//! What a rigid body's inertia can be, and the least repair of one that cannot be.
//!
//! A rigid body's inertia tensor about its centre of mass is symmetric positive definite,
//! and its principal moments `I1 <= I2 <= I3` satisfy the triangle inequality
//! `I1 + I2 >= I3`: with the principal axes as coordinates, `I1 = ∫(y² + z²) dm` and so
//! on, so `I1 + I2 - I3 = 2 ∫ z² dm >= 0` (Featherstone, *Rigid Body Dynamics
//! Algorithms*, 2008, §2.13; MuJoCo's compiler refuses a model that breaks it). A URDF
//! can still write any six numbers; the loader checks every inertial with [`check`] and,
//! when asked, repairs one that breaks only the triangle inequality with [`repair`].

use nalgebra::{Matrix3, SymmetricEigen};

/// Relative slack of the checks, as a fraction of the largest principal moment: what the
/// decimal digits of a file and the eigen-decomposition may lose. A real violation (the
/// shipped Panda's link 4 fell short by 9 % of its largest moment) is far beyond it.
pub const INERTIA_TOLERANCE: f64 = 1e-9;

/// Why an inertia tensor cannot be a rigid body's.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum InertiaProblem {
    /// An entry is NaN or infinite.
    #[error("the inertia tensor is not finite")]
    NotFinite,
    /// The tensor is not symmetric (a URDF's six numbers make a symmetric tensor by
    /// construction; this is for callers that pass a full matrix).
    #[error("the inertia tensor is not symmetric")]
    NotSymmetric,
    /// A principal moment is zero or negative.
    #[error("the inertia tensor is not positive definite")]
    NotPositiveDefinite,
    /// The two smaller principal moments sum to less than the largest.
    #[error(
        "the two smaller principal moments sum to {sum:e}, less than the largest, {largest:e} \
         (set robot.repair_inertia = true to raise them to the least values a rigid body \
         can have)"
    )]
    TriangleInequality {
        /// `I1 + I2`, kg m^2.
        sum: f64,
        /// `I3`, kg m^2.
        largest: f64,
    },
}

/// A tensor's principal moments (ascending) and axes (the matching columns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrincipalInertia {
    /// `I1 <= I2 <= I3`, kg m^2.
    pub moments: [f64; 3],
    /// Unit principal axes, column `i` for `moments[i]`.
    pub axes: Matrix3<f64>,
}

impl PrincipalInertia {
    /// The principal moments and axes of the symmetric tensor `inertia`.
    pub fn of(inertia: &Matrix3<f64>) -> Self {
        let eigen = SymmetricEigen::new(*inertia);
        let mut order = [0usize, 1, 2];
        order.sort_by(|a, b| eigen.eigenvalues[*a].total_cmp(&eigen.eigenvalues[*b]));
        let moments = order.map(|i| eigen.eigenvalues[i]);
        let axes = Matrix3::from_columns(
            &order.map(|i| -> nalgebra::Vector3<f64> { eigen.eigenvectors.column(i).into_owned() }),
        );
        Self { moments, axes }
    }

    /// The tensor these moments and axes describe.
    pub fn tensor(&self) -> Matrix3<f64> {
        let [a, b, c] = self.moments;
        self.axes * Matrix3::from_diagonal(&nalgebra::Vector3::new(a, b, c)) * self.axes.transpose()
    }
}

/// Checks that `inertia` (about the centre of mass, any axes) can be a rigid body's:
/// symmetric, positive definite, and its principal moments within the triangle
/// inequality, each up to [`INERTIA_TOLERANCE`] of the largest moment.
pub fn check(inertia: &Matrix3<f64>) -> Result<(), InertiaProblem> {
    // Before the eigen-decomposition, whose iteration need not end on NaN.
    if !inertia.iter().all(|v| v.is_finite()) {
        return Err(InertiaProblem::NotFinite);
    }
    let scale = inertia.abs().max();
    if (inertia - inertia.transpose()).abs().max() > INERTIA_TOLERANCE * scale {
        return Err(InertiaProblem::NotSymmetric);
    }
    let [i1, i2, i3] = PrincipalInertia::of(inertia).moments;
    if i1 <= 0.0 {
        return Err(InertiaProblem::NotPositiveDefinite);
    }
    if i1 + i2 < i3 * (1.0 - INERTIA_TOLERANCE) {
        return Err(InertiaProblem::TriangleInequality {
            sum: i1 + i2,
            largest: i3,
        });
    }
    Ok(())
}

/// The least repair of a tensor that breaks only the triangle inequality: the two smaller
/// principal moments raised by half the deficit each (the smallest change in the
/// Euclidean norm of the moments that makes `I1 + I2 = I3`), principal axes kept. A tensor
/// that passes [`check`] comes back unchanged; one that is not symmetric or not positive
/// definite cannot be repaired this way and is returned as the error.
pub fn repair(inertia: &Matrix3<f64>) -> Result<Matrix3<f64>, InertiaProblem> {
    match check(inertia) {
        Ok(()) => Ok(*inertia),
        Err(InertiaProblem::TriangleInequality { sum, largest }) => {
            let mut principal = PrincipalInertia::of(inertia);
            let half_deficit = (largest - sum) / 2.0;
            principal.moments[0] += half_deficit;
            principal.moments[1] += half_deficit;
            Ok(principal.tensor())
        }
        Err(problem) => Err(problem),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotated(moments: [f64; 3]) -> Matrix3<f64> {
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        r * Matrix3::from_diagonal(&nalgebra::Vector3::from(moments)) * r.transpose()
    }

    #[test]
    fn a_solid_box_passes() {
        // A 1 kg box of 0.1 x 0.2 x 0.3 m: I = m/12 (b² + c², ...).
        let m = 1.0 / 12.0;
        let tensor = rotated([m * (0.04 + 0.09), m * (0.01 + 0.09), m * (0.01 + 0.04)]);
        assert_eq!(check(&tensor), Ok(()));
        assert_eq!(repair(&tensor), Ok(tensor));
    }

    #[test]
    fn a_thin_rod_is_on_the_boundary_and_passes() {
        // A thin rod along z: I1 ~ 0 (but positive), I2 = I3.
        assert_eq!(check(&rotated([1e-9, 0.5, 0.5])), Ok(()));
    }

    #[test]
    fn the_old_panda_link4_breaks_the_triangle_inequality_and_is_repaired_minimally() {
        let tensor = rotated([0.00368, 0.00796, 0.01274]);
        match check(&tensor) {
            Err(InertiaProblem::TriangleInequality { sum, largest }) => {
                assert!((sum - 0.01164).abs() < 1e-12, "sum {sum}");
                assert!((largest - 0.01274).abs() < 1e-12, "largest {largest}");
            }
            other => panic!("expected a triangle-inequality violation, got {other:?}"),
        }
        let fixed = repair(&tensor).expect("repairable");
        assert_eq!(check(&fixed), Ok(()));
        let before = PrincipalInertia::of(&tensor);
        let after = PrincipalInertia::of(&fixed);
        // Each smaller moment rises by half of the 0.0011 deficit; the largest is kept.
        for (got, want) in after.moments.iter().zip([0.00423, 0.00851, 0.01274]) {
            assert!((got - want).abs() < 1e-12, "moments {:?}", after.moments);
        }
        // The axes are kept (up to sign).
        for i in 0..3 {
            let dot = before.axes.column(i).dot(&after.axes.column(i)).abs();
            assert!((dot - 1.0).abs() < 1e-9, "axis {i} moved: |cos| = {dot}");
        }
    }

    #[test]
    fn indefinite_and_asymmetric_tensors_are_refused_and_not_repaired() {
        let indefinite = rotated([-0.001, 0.01, 0.01]);
        assert_eq!(check(&indefinite), Err(InertiaProblem::NotPositiveDefinite));
        assert_eq!(
            repair(&indefinite),
            Err(InertiaProblem::NotPositiveDefinite)
        );
        assert_eq!(
            check(&rotated([0.0, 0.01, 0.01])),
            Err(InertiaProblem::NotPositiveDefinite)
        );
        let mut asymmetric = rotated([0.01, 0.01, 0.01]);
        asymmetric[(0, 1)] += 0.001;
        assert_eq!(check(&asymmetric), Err(InertiaProblem::NotSymmetric));
    }

    #[test]
    fn nan_is_refused() {
        let mut tensor = rotated([0.01, 0.01, 0.01]);
        tensor[(2, 2)] = f64::NAN;
        assert_eq!(check(&tensor), Err(InertiaProblem::NotFinite));
        assert_eq!(repair(&tensor), Err(InertiaProblem::NotFinite));
    }
}
