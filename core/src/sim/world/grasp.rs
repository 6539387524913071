//! The gripper: pinching what lies between the closing fingers, holding it, letting go.

use super::*;

impl World {
    pub(super) fn update_grasped(&mut self, old_tcp: &Pose, new_tcp: &Pose) {
        let Some(g) = self.grasp else { return };
        match g.kind {
            GraspKind::Rigid(rel) => {
                self.move_body(g.body, new_tcp.mul(&rel));
                self.bodies[g.body].support = None;
            }
            GraspKind::Handle(point) => {
                let body = &self.bodies[g.body];
                let BodyKind::Articulated { joint, rest, q, .. } = body.kind.clone() else { return };
                let dq = match joint {
                    Joint::Prismatic { axis } => (new_tcp.pos - old_tcp.pos).dot(rest.rot * axis),
                    Joint::Revolute { axis } => {
                        let rel = (new_tcp.rot * old_tcp.rot.conjugate()).normalize();
                        let ax = body.pose.rot * axis;
                        2.0 * Vec3::new(rel.x, rel.y, rel.z).dot(ax).atan2(rel.w)
                    }
                };
                let old_pose = self.bodies[g.body].pose;
                self.bodies[g.body].set_joint_value(q + dq);
                let new_pose = self.bodies[g.body].pose;
                self.bodies[g.body].pose = old_pose;
                self.move_body(g.body, new_pose);
                let handle = self.bodies[g.body].pose.transform_point(point);
                if handle.distance(new_tcp.pos) > SLIP_DIST {
                    self.grasp = None;
                }
            }
        }
    }

    /// Gripper command: close (> 0) pinches whatever lies between the fingers, open (<= 0) releases.
    pub(super) fn update_gripper(&mut self, cmd: f32, tcp: &Pose) -> bool {
        if cmd <= 0.0 {
            let released = self.grasp.take().is_some();
            self.gripper = (self.gripper + GRIPPER_SPEED).min(GRIPPER_OPEN);
            return released;
        }
        if self.grasp.is_some() {
            return false;
        }
        let gap = self.gripper_gap();
        let new_gap = hand::gap_of_units(self.gripper - GRIPPER_SPEED);
        // The widest pinchable body between the fingers decides where they stop.
        let mut best: Option<(usize, f32, f32)> = None;
        for (i, b) in self.bodies.iter().enumerate() {
            if matches!(b.kind, BodyKind::Static) {
                continue;
            }
            if let Some((lo, hi)) = hand::pinch_extent(tcp, &b.pose, b.colliders(), gap) {
                let reach = hi.max(-lo);
                if reach * 2.0 >= new_gap && best.is_none_or(|(_, l, h)| reach > h.max(-l)) {
                    best = Some((i, lo, hi));
                }
            }
        }
        match best {
            None => {
                self.gripper = (self.gripper - GRIPPER_SPEED).max(0.0);
                false
            }
            Some((i, lo, hi)) => {
                let width = (hi - lo).max(0.0);
                self.gripper = hand::units_of_gap(width);
                let body = &self.bodies[i];
                if body.is_free() {
                    // The closing fingers centre the body between them, unless that would push it
                    // into something else (then they simply stop on it).
                    let shift = tcp.transform_vector(Vec3::new(0.0, -(lo + hi) * 0.5, 0.0));
                    let pose = Pose::new(body.pose.pos + shift, body.pose.rot);
                    let clear = self.bodies.iter().enumerate().all(|(j, o)| {
                        j == i
                            || o.support == Some(i)
                            || !collide::intersects(
                                body.colliders(),
                                &pose,
                                o.colliders(),
                                &o.pose,
                                PENETRATION_TOL,
                            )
                    });
                    if clear {
                        self.move_body(i, pose);
                    }
                    let rel = tcp.inverse().mul(&self.bodies[i].pose);
                    self.bodies[i].support = None;
                    self.grasp = Some(Grasp { body: i, kind: GraspKind::Rigid(rel) });
                } else {
                    let point = body.pose.inverse().transform_point(tcp.pos);
                    self.grasp = Some(Grasp { body: i, kind: GraspKind::Handle(point) });
                }
                true
            }
        }
    }
}
