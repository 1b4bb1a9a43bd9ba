//! Rigid-body dynamics terms from the URDF inertials: gravity torques and the joint-space
//! mass matrix of the serial chain, from composite inertias (the composite-rigid-body
//! algorithm, Featherstone 2008, ch. 6; Siciliano et al. 2009, eq. 7.32 and 7.39 give the
//! same terms as sums over link Jacobians):
//!
//! - every link's spatial inertia about the world origin (mass `m`, first moment `h = m c`,
//!   rotational inertia `J = R I Rᵀ + m (|c|² 1 − c cᵀ)`) summed from the tip, so
//!   composite `k` is everything joint `k` moves;
//! - a joint's motion `S = (ω, v_O)`: `(a, p × a)` for a revolute joint with world axis `a`
//!   through `p`, `(0, a)` for a prismatic one;
//! - `M_ab = S_aᵀ I_b S_b` with `I_b` the composite of the outer joint b (a before b in
//!   the chain), i.e. `ω_a · (J ω_b + h × v_b) + v_a · (m v_b + ω_b × h)`;
//! - `g_a = −S_a · (gravity wrench of composite a)`: the joint torques that hold the arm
//!   still against gravity `g` (a world vector, e.g. `(0, 0, −9.81)`).
//!
//! Pure and allocation-free once the workspace has grown.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::error::KinematicsError;
use crate::kinematics::Frame;
use crate::robot::{JointKind, Robot};

/// A spatial inertia about the world origin: mass, first moment `m c`, and rotational
/// inertia about the origin.
#[derive(Debug, Clone, Copy)]
struct SpatialInertia {
    mass: f64,
    moment: Vector3<f64>,
    rotational: Matrix3<f64>,
}

impl SpatialInertia {
    const ZERO: Self = Self {
        mass: 0.0,
        moment: Vector3::new(0.0, 0.0, 0.0),
        rotational: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    fn add(&mut self, other: &Self) {
        self.mass += other.mass;
        self.moment += other.moment;
        self.rotational += other.rotational;
    }
}

/// A joint's unit motion about the world origin: angular velocity and the velocity of
/// the body point at the origin.
fn joint_motion(robot: &Robot, frames: &[Frame], joint: usize) -> (Vector3<f64>, Vector3<f64>) {
    let frame = &frames[joint + 1];
    let axis = frame.rotation * robot.joints[joint].axis;
    match robot.joints[joint].kind {
        JointKind::Revolute => (axis, frame.translation.cross(&axis)),
        JointKind::Prismatic => (Vector3::zeros(), axis),
        JointKind::Fixed => (Vector3::zeros(), Vector3::zeros()),
    }
}

/// Scratch space for the dynamics terms, reused across calls.
#[derive(Debug, Clone)]
pub struct DynamicsWorkspace {
    /// `composites[l]`: the spatial inertia of links `l..` (what joint `l - 1` moves).
    composites: Vec<SpatialInertia>,
    /// Per degree of freedom: its joint's motion, and the momentum `I S` of its composite.
    motions: Vec<(Vector3<f64>, Vector3<f64>)>,
    momenta: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl DynamicsWorkspace {
    /// A workspace sized for `robot`.
    pub fn new(robot: &Robot) -> Self {
        Self {
            composites: vec![SpatialInertia::ZERO; robot.links().len() + 1],
            motions: vec![(Vector3::zeros(), Vector3::zeros()); robot.dof()],
            momenta: vec![(Vector3::zeros(), Vector3::zeros()); robot.dof()],
        }
    }
}

impl Robot {
    /// Fills `workspace.composites` for the configuration whose link frames are `frames`.
    fn composite_inertias(
        &self,
        frames: &[Frame],
        workspace: &mut DynamicsWorkspace,
    ) -> Result<(), KinematicsError> {
        if frames.len() != self.links.len() {
            return Err(KinematicsError::NoSuchLink {
                index: frames.len(),
                links: self.links.len(),
            });
        }
        let composites = &mut workspace.composites;
        composites.resize(self.links.len() + 1, SpatialInertia::ZERO);
        composites[self.links.len()] = SpatialInertia::ZERO;
        for (index, link) in self.links.iter().enumerate().rev() {
            let mut composite = composites[index + 1];
            if let Some(inertial) = &link.inertial {
                let frame = &frames[index];
                let com = frame.transform_point(&inertial.com);
                let about_com = frame.rotation * inertial.inertia * frame.rotation.transpose();
                let parallel =
                    Matrix3::from_diagonal_element(com.norm_squared()) - com * com.transpose();
                composite.add(&SpatialInertia {
                    mass: inertial.mass,
                    moment: com * inertial.mass,
                    rotational: about_com + parallel * inertial.mass,
                });
            }
            composites[index] = composite;
        }
        Ok(())
    }

    /// Joint torques that balance gravity at the configuration whose link frames are
    /// `frames`, written into `tau` (length `dof`).
    pub fn gravity_torques_into(
        &self,
        frames: &[Frame],
        gravity: &Vector3<f64>,
        workspace: &mut DynamicsWorkspace,
        tau: &mut DVector<f64>,
    ) -> Result<(), KinematicsError> {
        if tau.len() != self.dof() {
            *tau = DVector::zeros(self.dof());
        }
        self.composite_inertias(frames, workspace)?;
        for (column, &joint) in self.dof_joints.iter().enumerate() {
            let composite = &workspace.composites[joint + 1];
            let (angular, linear) = joint_motion(self, frames, joint);
            // The gravity wrench about the origin: force m g, moment h × g.
            let force = gravity * composite.mass;
            let moment = composite.moment.cross(gravity);
            tau[column] = -(angular.dot(&moment) + linear.dot(&force));
        }
        Ok(())
    }

    /// The joint-space mass matrix at the configuration whose link frames are `frames`,
    /// written into `mass` (dof x dof, symmetric positive definite for a real arm).
    pub fn mass_matrix_into(
        &self,
        frames: &[Frame],
        workspace: &mut DynamicsWorkspace,
        mass: &mut DMatrix<f64>,
    ) -> Result<(), KinematicsError> {
        let n = self.dof();
        if mass.shape() != (n, n) {
            *mass = DMatrix::zeros(n, n);
        }
        self.composite_inertias(frames, workspace)?;
        workspace
            .motions
            .resize(n, (Vector3::zeros(), Vector3::zeros()));
        workspace
            .momenta
            .resize(n, (Vector3::zeros(), Vector3::zeros()));
        for (column, &joint) in self.dof_joints.iter().enumerate() {
            let c = &workspace.composites[joint + 1];
            let (angular, linear) = joint_motion(self, frames, joint);
            workspace.motions[column] = (angular, linear);
            workspace.momenta[column] = (
                c.rotational * angular + c.moment.cross(&linear),
                linear * c.mass + angular.cross(&c.moment),
            );
        }
        // dof_joints run from the base out: for a <= b, composite b is inside a's.
        for b in 0..n {
            let (momentum_angular, momentum_linear) = &workspace.momenta[b];
            for a in 0..=b {
                let (angular, linear) = &workspace.motions[a];
                let value = angular.dot(momentum_angular) + linear.dot(momentum_linear);
                mass[(a, b)] = value;
                mass[(b, a)] = value;
            }
        }
        Ok(())
    }
}

/// The sim's joint drive law (`sim.drive`), as the sim applies it and a controller
/// predicts it: a PD towards the target `(q*, qd*)` written as a velocity loop, `v* = w/(2z)
/// (q* - q) + qd*` (scaled down as a whole to stay inside the joint velocity limits, so a
/// far target is approached at the limit speed instead of with an unbounded PD push) and
/// the commanded acceleration `a = 2 z w (v* - qd)`, which is exactly `w^2 (q* - q) + 2 z
/// w (qd* - qd)` inside the limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveLaw {
    /// Natural frequency `w` of the closed loop, rad/s.
    pub natural_frequency: f64,
    /// Damping ratio `z` of the closed loop.
    pub damping_ratio: f64,
}

impl DriveLaw {
    /// The acceleration the drive commands for the target `(q_target, qd_target)` with
    /// the arm at `(q, qd)` and the joints' `limits`, into `a` (all of one length).
    pub fn acceleration(
        &self,
        limits: &[crate::robot::JointLimits],
        q: &[f64],
        qd: &[f64],
        q_target: &[f64],
        qd_target: &[f64],
        a: &mut [f64],
    ) {
        let (w, z) = (self.natural_frequency, self.damping_ratio);
        let mut velocity_scale: f64 = 1.0;
        for k in 0..a.len() {
            let v = w / (2.0 * z) * (q_target[k] - q[k]) + qd_target[k];
            a[k] = v;
            let limit = limits[k].velocity;
            if v.abs() > limit {
                velocity_scale = velocity_scale.min(limit / v.abs());
            }
        }
        for k in 0..a.len() {
            a[k] = 2.0 * z * w * (velocity_scale * a[k] - qd[k]);
        }
    }
}
