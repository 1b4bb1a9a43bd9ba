//! The joint drives: torques computed every tick and applied as joint torques.
//!
//! rapier's built-in multibody motors leave a steady-state error under gravity
//! and, with the Panda's torque caps, overshoot steps strongly (measured with a prototype),
//! so the world computes the drive torques itself every tick and applies them as joint
//! torques (equal and opposite on the two bodies of each joint, which rapier maps exactly
//! onto that joint's degree of freedom):
//!
//! `tau = M(q) a + g(q)` with `a = w^2 (q* - q) + 2 z w (qd* - qd)`, each joint clamped
//! to its cap,
//!
//! a PD law towards the commanded position and velocity (PyBullet's POSITION_CONTROL
//! semantics as the study used them: PD towards the target, torque capped per joint),
//! scaled by the joint-space mass matrix `M(q)` so every joint and pose has the same
//! closed-loop response, with gravity compensation `g(q)`; both terms come from the URDF
//! inertials through the model crate. The configured viscous joint damping `c` is applied
//! by rapier, implicitly over each substep, and the drive compensates it the way it
//! compensates gravity: `+ c qd`, and the `M(q) a` term made the torque that changes the
//! velocities by `dt a` over the tick's substeps through that implicit damping
//! ([`damped_drive_torque`]; at one substep `(M(q) + dt c) a`). Without the first, 0.1 N m
//! s/rad on the wrist would make joint 7 crawl towards its target; without the second
//! (until session 22) joint 7, about 2e-4 kg m^2, took a third of the acceleration its law
//! asked for. With the drives off the damping acts alone.
//! When a torque cap is reached the PD acceleration is scaled down as a whole, so the
//! arm slows down along the same joint-space direction instead of being thrown off it;
//! likewise the PD's velocity demand is scaled to stay inside the joint velocity limits.
//! Targets are clamped into the joint limits (rapier's limit constraints are a backstop),
//! so a target beyond a limit brings the joint to the limit, not through it.

use nalgebra::{DMatrix, DVector};
use zenarm_geometry::shape::from_na;
use zenarm_model::{DriveLaw, JointKind};

use super::World;

impl World {
    /// Computes the drive torques for the current state and target into `self.torque`.
    ///
    /// `tau = M a + b` with the PD acceleration `a` and the bias `b = c qd + g(q)`. When a
    /// joint's cap would be exceeded, `a` is scaled down as a whole (the largest
    /// `s` in `[0, 1]` with `|M s a + b| <= cap` on every joint) rather than clipping
    /// joints one by one: clipping one joint of a mass-matrix-coupled law leaves the
    /// others with coupling torques nothing cancels, which throws them past their target.
    pub(super) fn compute_drive_torques(&mut self) {
        if !self.drives_enabled {
            self.torque.fill(0.0);
            return;
        }
        // The PD acceleration (as a velocity loop, inside the velocity limits).
        DriveLaw {
            natural_frequency: self.settings.natural_frequency,
            damping_ratio: self.settings.damping_ratio,
        }
        .acceleration(
            &self.limits,
            &self.q,
            &self.qd,
            &self.target_q,
            &self.target_qd,
            self.accel.as_mut_slice(),
        );
        if self
            .robot
            .mass_matrix_into(&self.frames, &mut self.workspace, &mut self.mass)
            .is_ok()
        {
            let substeps = self.solver_iterations.max(1);
            damped_drive_torque(
                &self.mass,
                self.settings.joint_damping,
                self.settings.dt,
                substeps,
                &self.accel,
                &mut self.drive_torque,
                &mut self.damped_drive,
            );
        } else {
            self.drive_torque.copy_from(&self.accel);
        }
        for (b, qd) in self.bias_torque.iter_mut().zip(&self.qd) {
            *b = self.settings.joint_damping * qd;
        }
        if self.settings.gravity_compensation
            && self
                .robot
                .gravity_torques_into(
                    &self.frames,
                    &self.settings.gravity,
                    &mut self.workspace,
                    &mut self.gravity_torque,
                )
                .is_ok()
        {
            self.bias_torque += &self.gravity_torque;
        }
        let mut scale: f64 = 1.0;
        for k in 0..self.torque.len() {
            let (m, b, cap) = (
                self.drive_torque[k],
                self.bias_torque[k],
                self.settings.max_torque[k],
            );
            let room = if m > 0.0 { cap - b } else { -cap - b };
            if m != 0.0 {
                scale = scale.min((room / m).max(0.0));
            }
        }
        for (k, tau) in self.torque.iter_mut().enumerate() {
            let cap = self.settings.max_torque[k];
            *tau = (scale * self.drive_torque[k] + self.bias_torque[k]).clamp(-cap, cap);
        }
    }

    pub(super) fn apply_torques(&mut self) {
        let bodies = &mut self.physics.bodies;
        for handle in &self.arm_bodies {
            if let Some(body) = bodies.get_mut(*handle) {
                body.reset_torques(false);
                body.reset_forces(false);
            }
        }
        for (dof, &tau) in self.dofs.iter().zip(&self.torque) {
            let frame = &self.frames[dof.child_link];
            let axis = from_na(&(frame.rotation * dof.axis));
            let (child, parent) = (
                self.arm_bodies[dof.child_body],
                self.arm_bodies[dof.parent_body],
            );
            match dof.kind {
                JointKind::Prismatic => {
                    // Equal and opposite forces at one point: no moment on other joints.
                    let point = from_na(&frame.translation);
                    if let Some(b) = bodies.get_mut(child) {
                        b.add_force_at_point(axis * tau, point, true);
                    }
                    if let Some(b) = bodies.get_mut(parent) {
                        b.add_force_at_point(-axis * tau, point, true);
                    }
                }
                _ => {
                    if let Some(b) = bodies.get_mut(child) {
                        b.add_torque(axis * tau, true);
                    }
                    if let Some(b) = bodies.get_mut(parent) {
                        b.add_torque(-axis * tau, true);
                    }
                }
            }
        }
    }
}

/// Scratch for [`damped_drive_torque`], sized once for the arm (no allocation per tick:
/// the factorisations take their matrix by value and give it back).
#[derive(Debug, Clone)]
pub(crate) struct DampedDriveScratch {
    factor: DMatrix<f64>,
    step: DMatrix<f64>,
    power: DMatrix<f64>,
    product: DMatrix<f64>,
    column: DVector<f64>,
}

impl DampedDriveScratch {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            factor: DMatrix::zeros(n, n),
            step: DMatrix::zeros(n, n),
            power: DMatrix::zeros(n, n),
            product: DMatrix::zeros(n, n),
            column: DVector::zeros(n),
        }
    }
}

/// The drive's torque for a tick of `substeps` substeps of `h = dt / substeps` that
/// changes the joint velocities by `dt a`, with the viscous joint damping `c` that rapier
/// makes implicit over each substep (it solves `(M + h c) (v' - v) / h = tau - c v`), the
/// damping's own `c v` at the tick's start left to the caller's bias torque.
///
/// With `A = (M + h c)^-1 M` (symmetric: a function of `M`), the substeps take `v_0` to
/// `A^n v_0 + (1 - A^n) tau / c`, so `tau = c v_0 + c dt (1 - A^n)^-1 a`; at one substep
/// that is `(M + dt c) a + c v_0`, without damping `M a + c v_0`. `M a` alone (what the
/// drive took before) gave the wrist, about 2e-4 kg m^2 about joint 7 against `h c` =
/// 4e-4 at one substep, a third of the acceleration its law asked for (BENCHMARKS.md,
/// "Session 22"). Should a factorisation fail (it should not: `M` is positive definite),
/// `M a`.
pub(crate) fn damped_drive_torque(
    mass: &DMatrix<f64>,
    damping: f64,
    dt: f64,
    substeps: usize,
    a: &DVector<f64>,
    out: &mut DVector<f64>,
    scratch: &mut DampedDriveScratch,
) {
    let n = mass.nrows();
    let h = dt / substeps.max(1) as f64;
    if damping <= 0.0 || h <= 0.0 || !h.is_finite() {
        mass.mul_to(a, out);
        return;
    }
    if substeps <= 1 {
        mass.mul_to(a, out);
        out.axpy(h * damping, a, 1.0);
        return;
    }
    let s = scratch;
    // A = (M + h c)^-1 M: M + h c factorised, M solved for in place.
    s.factor.copy_from(mass);
    for k in 0..n {
        s.factor[(k, k)] += h * damping;
    }
    s.step.copy_from(mass);
    if !factor_and_solve(&mut s.factor, &mut s.step) {
        mass.mul_to(a, out);
        return;
    }
    // 1 - A^n.
    s.power.copy_from(&s.step);
    for _ in 1..substeps {
        s.power.mul_to(&s.step, &mut s.product);
        std::mem::swap(&mut s.power, &mut s.product);
    }
    s.factor.fill_with_identity();
    s.factor -= &s.power;
    s.column.copy_from(a);
    if !factor_and_solve(&mut s.factor, &mut s.column) {
        mass.mul_to(a, out);
        return;
    }
    out.copy_from(&s.column);
    *out *= damping * dt;
}

/// Factorises the symmetric positive definite `matrix` (nalgebra's Cholesky, its lower
/// triangle read) and solves `matrix x = b` for `b` in place. `matrix` holds the factor
/// after, its storage reused (no allocation); `false`, and `matrix` zeroed, when it is
/// not positive definite.
fn factor_and_solve<C: nalgebra::Dim, S: nalgebra::StorageMut<f64, nalgebra::Dyn, C>>(
    matrix: &mut DMatrix<f64>,
    b: &mut nalgebra::Matrix<f64, nalgebra::Dyn, C, S>,
) -> bool {
    let n = matrix.nrows();
    let owned = std::mem::replace(matrix, DMatrix::zeros(0, 0));
    match nalgebra::Cholesky::new(owned) {
        Some(cholesky) => {
            cholesky.solve_mut(b);
            *matrix = cholesky.unpack_dirty();
            true
        }
        None => {
            // The factorisation took the matrix: a rare, failed tick allocates it again.
            *matrix = DMatrix::zeros(n, n);
            false
        }
    }
}
