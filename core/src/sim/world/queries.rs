//! Read-only geometric queries used by planners (scripted experts) and diagnostics.

use super::*;

impl World {
    /// Whether the open hand with finger gap `gap` would penetrate any body if its TCP were at `tcp`
    /// (world frame); bodies named in `ignore` are skipped. Used by planners.
    pub fn hand_blocked_at(&self, tcp: &Pose, gap: f32, ignore: &[&str]) -> bool {
        let hand = hand::hand_colliders(gap);
        self.bodies.iter().any(|b| {
            !ignore.contains(&b.name.as_str())
                && collide::intersects(&hand, tcp, b.colliders(), &b.pose, PENETRATION_TOL)
        })
    }

    /// Whether body `name` placed at `pose` would penetrate any other body except its support and
    /// the bodies resting on it. Used by planners.
    pub fn body_blocked_at(&self, name: &str, pose: &Pose) -> bool {
        let Some(i) = self.body_index(name) else { return true };
        let b = &self.bodies[i];
        self.bodies.iter().enumerate().any(|(j, o)| {
            j != i
                && b.support != Some(j)
                && o.support != Some(i)
                && collide::intersects(b.colliders(), pose, o.colliders(), &o.pose, PENETRATION_TOL)
        })
    }

    /// Names of the movable bodies that would lie between the fingers (gap `gap`) with the TCP at
    /// `tcp`: what closing the gripper there could pinch. Used by planners.
    pub fn between_fingers_at(&self, tcp: &Pose, gap: f32) -> Vec<&str> {
        self.bodies
            .iter()
            .filter(|b| !matches!(b.kind, BodyKind::Static))
            .filter(|b| hand::pinch_extent(tcp, &b.pose, b.colliders(), gap).is_some())
            .map(|b| b.name.as_str())
            .collect()
    }

    /// Names of the bodies the hand touches (within [`CONTACT_DIST`]), for diagnostics.
    pub fn hand_contacts(&self) -> Vec<&str> {
        let hand = hand::hand_colliders(self.gripper_gap());
        let tcp = self.tcp_pose();
        self.bodies
            .iter()
            .filter(|b| collide::distance(&hand, &tcp, b.colliders(), &b.pose, CONTACT_DIST) < CONTACT_DIST)
            .map(|b| b.name.as_str())
            .collect()
    }
}
