//! Quasi-static settling: released or pushed objects fall onto their supports and carry what
//! rests on them.

use super::*;

impl World {
    /// Lets every free object fall until it rests (used after building an init state).
    pub fn settle_all(&mut self) {
        for _ in 0..200 {
            self.moved = vec![true; self.bodies.len()];
            if !self.settle(1.0) {
                break;
            }
        }
        self.recompute_supports();
    }

    /// Drops every free, unheld body by up to `max_fall` onto whatever is below. Returns whether
    /// anything moved.
    pub(super) fn settle(&mut self, max_fall: f32) -> bool {
        let held = self.grasp.map(|g| g.body);
        let restless = |i: usize| {
            let b = &self.bodies[i];
            let moved = |j: usize| self.moved.get(j).copied().unwrap_or(true);
            b.support.is_none() || moved(i) || b.support.is_some_and(moved)
        };
        let mut order: Vec<usize> = (0..self.bodies.len())
            .filter(|&i| self.bodies[i].is_free() && Some(i) != held && restless(i))
            .collect();
        order.sort_by(|&a, &b| self.bodies[a].aabb().mins.z.total_cmp(&self.bodies[b].aabb().mins.z));
        let mut any = false;
        for i in order {
            let (drop, support) = self.drop_distance(i, max_fall);
            if drop > 1e-6 {
                let p = self.bodies[i].pose;
                self.move_body(i, Pose::new(p.pos - Vec3::Z * drop, p.rot));
                any = true;
            }
            self.bodies[i].support = support;
        }
        any
    }

    /// How far body `i` can fall (up to `max`) and what it lands on.
    pub(super) fn drop_distance(&self, i: usize, max: f32) -> (f32, Option<usize>) {
        let b = &self.bodies[i];
        let mut best = max;
        let mut support = None;
        let bb = b.aabb();
        let swept = Aabb::new(bb.mins - Vec3::Z * (max + 1e-3), bb.maxs + Vec3::Z * LIFT_EPS);
        for (j, o) in self.bodies.iter().enumerate() {
            if j == i || o.support == Some(i) || !swept.intersects(&o.aabb()) {
                continue;
            }
            // Cast from a little above so that resting (exactly touching) contacts are found.
            let raised = Pose::new(b.pose.pos + Vec3::Z * LIFT_EPS, b.pose.rot);
            let d = collide::cast(
                b.colliders(),
                &raised,
                -Vec3::Z,
                o.colliders(),
                &o.pose,
                best + LIFT_EPS + 1e-4,
            ) - LIFT_EPS;
            let d = d.max(0.0);
            if d <= best + 1e-5 && d < max {
                if d < best || support.is_none() {
                    support = Some(j);
                }
                best = best.min(d);
            }
        }
        (best.min(max), support)
    }

    pub(super) fn recompute_supports(&mut self) {
        let held = self.grasp.map(|g| g.body);
        for i in 0..self.bodies.len() {
            if self.bodies[i].is_free() && Some(i) != held {
                let (_, s) = self.drop_distance(i, 2e-3);
                self.bodies[i].support = s;
            } else {
                self.bodies[i].support = None;
            }
        }
    }

    /// Moves body `i` to `pose`, carrying whatever rests on it.
    pub(super) fn move_body(&mut self, i: usize, pose: Pose) {
        let old = self.bodies[i].pose;
        self.bodies[i].pose = pose;
        if let Some(m) = self.moved.get_mut(i) {
            *m = true;
        }
        let delta = pose.mul(&old.inverse());
        let held = self.grasp.map(|g| g.body);
        let riders: Vec<usize> = (0..self.bodies.len())
            .filter(|&j| j != i && self.bodies[j].support == Some(i) && Some(j) != held)
            .collect();
        for j in riders {
            let p = delta.mul(&self.bodies[j].pose);
            self.move_body(j, p);
        }
    }
}
