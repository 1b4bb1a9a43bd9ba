//! Building the arm in rapier and reading it back.
//!
//! Each movable joint's child link is a dynamic body; links behind fixed
//! joints are merged into their parent body (mass, inertia and capsules). The root is
//! fixed at the world origin. Arm links never collide with each other (self-contacts
//! off); they collide with obstacles, which are kinematic bodies moved to their commanded
//! pose at the next step. The arm never sleeps.
//!
//! The joints are rapier multibody joints, one per movable URDF joint, with the URDF
//! limits; the joint state is read back from the multibody after every step.

use nalgebra::Vector3;
use rapier3d_f64::prelude::*;
use zenarm_geometry::shape::from_na;
use zenarm_model::JointKind;

use super::{ARM_GROUP, OBSTACLE_GROUP, World, WorldError, WorldSettings};

/// rapier's sets and pipeline.
pub(super) struct Physics {
    pub(super) gravity: Vector,
    pub(super) params: IntegrationParameters,
    pub(super) pipeline: PhysicsPipeline,
    pub(super) islands: IslandManager,
    pub(super) broad_phase: BroadPhaseBvh,
    pub(super) narrow_phase: NarrowPhase,
    pub(super) bodies: RigidBodySet,
    pub(super) colliders: ColliderSet,
    pub(super) impulse_joints: ImpulseJointSet,
    pub(super) multibody_joints: MultibodyJointSet,
    pub(super) soft_bodies: SoftBodySet,
    pub(super) ccd: CCDSolver,
}

impl Physics {
    pub(super) fn new(settings: &WorldSettings) -> Self {
        Self {
            gravity: from_na(&settings.gravity),
            params: IntegrationParameters {
                dt: settings.dt,
                num_solver_iterations: settings.solver_iterations,
                ..IntegrationParameters::default()
            },
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
        }
    }

    pub(super) fn step(&mut self) {
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
    }
}

/// One degree of freedom of the arm in rapier terms.
#[derive(Debug, Clone, Copy)]
pub(super) struct Dof {
    pub(super) kind: JointKind,
    /// Index into `World::arm_bodies` of the joint's child body.
    pub(super) child_body: usize,
    /// Index into `World::arm_bodies` of the joint's parent body.
    pub(super) parent_body: usize,
    /// Index of the joint's child link in the robot (its frame is the joint frame).
    pub(super) child_link: usize,
    /// The joint axis in the child link frame.
    pub(super) axis: Vector3<f64>,
    /// Multibody link id of the child body.
    pub(super) multibody_link: usize,
    /// The joint's limited axis in rapier, if it has finite limits; the world switches
    /// the limit constraint on only in ticks where the joint can reach a limit.
    pub(super) limit_axis: Option<JointAxesMask>,
}

impl World {
    pub(super) fn build_arm(&mut self, start: &[f64]) -> Result<(), WorldError> {
        let robot = &self.robot;
        let physics = &mut self.physics;
        // Which body each link belongs to, and the link's pose in that body's frame.
        let mut link_body: Vec<(usize, Pose)> = vec![(0, Pose::IDENTITY)];
        let mut body_links: Vec<Vec<usize>> = vec![vec![0]];
        let mut joint_frames: Vec<(usize, usize, Pose, usize)> = Vec::new();
        for (j, joint) in robot.joints().iter().enumerate() {
            let (parent_body, parent_offset) = link_body[j];
            let origin = pose_from_matrix(&joint.origin_rotation, &joint.origin_translation);
            if joint.kind == JointKind::Fixed {
                link_body.push((parent_body, parent_offset * origin));
                body_links[parent_body].push(j + 1);
            } else {
                let body = body_links.len();
                body_links.push(vec![j + 1]);
                link_body.push((body, Pose::IDENTITY));
                joint_frames.push((parent_body, body, parent_offset * origin, j));
            }
        }
        let arm_groups =
            InteractionGroups::new(ARM_GROUP, OBSTACLE_GROUP, InteractionTestMode::And);
        let mut handles = Vec::with_capacity(body_links.len());
        for (b, links) in body_links.iter().enumerate() {
            let mut mass = MassProperties::default();
            for &l in links {
                if let Some(inertial) = &robot.links()[l].inertial {
                    let local = MassProperties::with_inertia_matrix(
                        from_na(&inertial.com),
                        inertial.mass,
                        mat3(&inertial.inertia),
                    );
                    mass += local.transform_by(&link_body[l].1);
                }
            }
            let builder = if b == 0 {
                RigidBodyBuilder::fixed()
            } else {
                if mass.mass() <= 0.0 {
                    return Err(WorldError::MasslessLink {
                        link: robot.links()[links[0]].name.clone(),
                    });
                }
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(mass)
                    .can_sleep(false)
            };
            let handle = physics.bodies.insert(builder);
            for capsule in robot
                .capsules()
                .iter()
                .filter(|c| links.contains(&c.link_index))
            {
                let offset = link_body[capsule.link_index].1;
                let collider = ColliderBuilder::capsule_from_endpoints(
                    offset * from_na(&capsule.a),
                    offset * from_na(&capsule.b),
                    capsule.radius,
                )
                .density(0.0)
                .collision_groups(arm_groups);
                physics
                    .colliders
                    .insert_with_parent(collider, handle, &mut physics.bodies);
            }
            handles.push(handle);
        }
        let mut dofs = Vec::with_capacity(joint_frames.len());
        let mut root = None;
        for (parent_body, child_body, frame, j) in joint_frames {
            let joint = &robot.joints()[j];
            let axis = from_na(&joint.axis);
            // rapier's free axis is local x of the joint frames: rotate x onto the URDF axis.
            let align = Pose::from_rotation(Rotation::from_rotation_arc(Vector::X, axis));
            let (mask, free_axis) = match joint.kind {
                JointKind::Prismatic => (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX),
                _ => (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX),
            };
            let mut builder = GenericJointBuilder::new(mask)
                .local_frame1(frame * align)
                .local_frame2(align)
                .contacts_enabled(false);
            let mut limit_axis = None;
            if let Some(limits) = joint.limits
                && limits.lower.is_finite()
                && limits.upper.is_finite()
            {
                builder = builder.limits(free_axis, [limits.lower, limits.upper]);
                limit_axis = Some(JointAxesMask::from(free_axis));
            }
            let handle = physics
                .multibody_joints
                .insert(handles[parent_body], handles[child_body], builder, true)
                .ok_or_else(|| WorldError::Multibody {
                    joint: joint.name.clone(),
                })?;
            root.get_or_insert(handle);
            dofs.push(Dof {
                kind: joint.kind,
                child_body,
                parent_body,
                child_link: j + 1,
                axis: joint.axis,
                multibody_link: 0,
                limit_axis,
            });
        }
        self.arm_bodies = handles;
        let Some(root) = root else {
            // No movable joint: nothing to drive, nothing to simulate but obstacles.
            self.dofs = dofs;
            return Ok(());
        };
        self.root_joint = root;
        let bodies = &mut physics.bodies;
        let Some((multibody, _)) = physics.multibody_joints.get_mut(root) else {
            return Err(WorldError::Multibody {
                joint: robot.joints()[0].name.clone(),
            });
        };
        // A new multibody root starts as a free 6-DoF joint and collapses to fixed on its
        // first forward kinematics: do that now so per-DoF data is indexed by our DoFs.
        multibody.forward_kinematics(bodies, true);
        multibody.set_self_contacts_enabled(false);
        multibody.damping_mut().fill(self.settings.joint_damping);
        multibody.apply_displacements(start);
        multibody.forward_kinematics(bodies, false);
        multibody.update_rigid_bodies(bodies, false);
        for dof in &mut dofs {
            let handle = self.arm_bodies[dof.child_body];
            if let Some(link) = physics.multibody_joints.rigid_body_link(handle) {
                dof.multibody_link = link.id;
            }
        }
        self.dofs = dofs;
        Ok(())
    }

    /// Switches each joint's limit constraint on in a tick where the joint can reach its
    /// limit ([`World::limit_within_reach`]) and off otherwise; returns whether any is
    /// on. Off changes nothing a step computes: rapier's limit constraint is bounded to
    /// a zero impulse until the joint has crossed its limit, so it only costs its set-up
    /// (a mass-matrix solve per joint) in the ticks it cannot act.
    pub(super) fn set_limit_constraints(&mut self) -> bool {
        let mut any = false;
        for k in 0..self.dofs.len() {
            let on = self.limit_within_reach(k);
            any |= on;
            let (Some(axis), link_id) = (self.dofs[k].limit_axis, self.dofs[k].multibody_link)
            else {
                continue;
            };
            if let Some((multibody, _)) = self.physics.multibody_joints.get_mut(self.root_joint)
                && let Some(link) = multibody.link_mut(link_id)
            {
                link.joint.data.limit_axes.set(axis, on);
            }
        }
        any
    }

    pub(super) fn read_joint_state(&mut self) {
        let Some((multibody, _)) = self.physics.multibody_joints.get(self.root_joint) else {
            return;
        };
        for (k, dof) in self.dofs.iter().enumerate() {
            if let Some(link) = multibody.link(dof.multibody_link) {
                let coordinate = match dof.kind {
                    JointKind::Prismatic => 0,
                    _ => 3,
                };
                self.q[k] = link.joint().coords()[coordinate];
                self.qd[k] = multibody.joint_velocity(link)[0];
            }
        }
    }
}

fn pose_from_matrix(rotation: &nalgebra::Matrix3<f64>, translation: &Vector3<f64>) -> Pose {
    Pose::from_translation(from_na(translation))
        * Pose::from_rotation(Rotation::from_mat3(&mat3(rotation)))
}

fn mat3(m: &nalgebra::Matrix3<f64>) -> Matrix {
    Matrix::from_cols(
        Vector::new(m[(0, 0)], m[(1, 0)], m[(2, 0)]),
        Vector::new(m[(0, 1)], m[(1, 1)], m[(2, 1)]),
        Vector::new(m[(0, 2)], m[(1, 2)], m[(2, 2)]),
    )
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;
    use zenarm_config::SimConfig;
    use zenarm_model::{DynamicsWorkspace, PANDA_READY, Robot};

    use crate::{World, WorldSettings};

    /// rapier's own multibody mass matrix (read as `diag(M⁻¹)` through
    /// `Multibody::dof_inverse_inertia`, which builds it with `update_mass_matrix`, the
    /// function zenarm's patched rapier changes) equals the model's composite-rigid-body
    /// one, at the ready pose and at poses across the joint ranges: a patch that left
    /// out a column some link's Jacobian needs would not.
    #[test]
    fn rapiers_multibody_mass_matrix_is_the_models() {
        let robot = Robot::panda();
        let settings = WorldSettings::from_config(&SimConfig::default(), &robot).expect("settings");
        let mut world = World::new(robot.clone(), settings, &PANDA_READY).expect("world");
        let mut workspace = DynamicsWorkspace::new(&robot);
        let mut mass = DMatrix::zeros(0, 0);
        let limits = robot.limits();
        let mut poses = vec![PANDA_READY.to_vec()];
        for k in 1..=6 {
            // Spread over each joint's range, every joint at a different fraction.
            let pose = limits
                .iter()
                .enumerate()
                .map(|(j, l)| {
                    let s = ((k * (j + 3)) % 7) as f64 / 7.0 + 0.05;
                    l.lower + s * (l.upper - l.lower)
                })
                .collect();
            poses.push(pose);
        }
        for pose in &poses {
            world.reset(pose).expect("reset");
            // One step: rapier sets the bodies' world mass properties in its pipeline.
            world.step();
            let q = world.q().to_vec();
            let physics = &mut world.physics;
            let (multibody, _) = physics
                .multibody_joints
                .get_mut(world.root_joint)
                .expect("the arm's multibody");
            let rapier = multibody.dof_inverse_inertia(&physics.bodies);
            let frames = robot.forward_kinematics(&q).expect("fk");
            robot
                .mass_matrix_into(&frames, &mut workspace, &mut mass)
                .expect("M");
            let inverse = mass.clone().try_inverse().expect("M is invertible");
            assert_eq!(rapier.len(), 7);
            for i in 0..7 {
                let model = inverse[(i, i)];
                assert!(
                    (rapier[i] - model).abs() <= 1e-9 * model.abs(),
                    "at {q:?}, joint {}: rapier {} against the model's {model}",
                    i + 1,
                    rapier[i]
                );
            }
        }
    }
}
