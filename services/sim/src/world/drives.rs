//! The joint drives: torques computed every tick and applied as joint torques.
//!
//! rapier's built-in multibody motors leave a steady-state error under gravity
//! and, with the Panda's torque caps, overshoot steps strongly (measured with a prototype),
//! so the world computes the drive torques itself every tick and applies them as joint
//! torques (equal and opposite on the two bodies of each joint, which rapier maps exactly
//! onto that joint's degree of freedom):
//!
//! `tau = M(q) (w^2 (q* - q) + 2 z w (qd* - qd)) + g(q)`, each joint clamped to its cap,
//!
//! a PD law towards the commanded position and velocity (PyBullet's POSITION_CONTROL
//! semantics as the study used them: PD towards the target, torque capped per joint),
//! scaled by the joint-space mass matrix `M(q)` so every joint and pose has the same
//! closed-loop response, with gravity compensation `g(q)`; both terms come from the URDF
//! inertials through the model crate. The configured viscous joint damping `c` is applied
//! by rapier (implicitly), and the drive compensates it with `+ c qd` the way it
//! compensates gravity: without that, 0.1 N m s/rad on the wrist's ~1e-3 kg m^2 would
//! make joint 7 crawl towards its target. With the drives off the damping acts alone.
//! When a torque cap is reached the PD acceleration is scaled down as a whole, so the
//! arm slows down along the same joint-space direction instead of being thrown off it;
//! likewise the PD's velocity demand is scaled to stay inside the joint velocity limits.
//! Targets are clamped into the joint limits (rapier's limit constraints are a backstop),
//! so a target beyond a limit brings the joint to the limit, not through it.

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
            self.mass.mul_to(&self.accel, &mut self.drive_torque);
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
