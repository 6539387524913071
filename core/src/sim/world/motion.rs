//! How far a commanded hand motion gets: the largest collision-free fraction of the joint motion,
//! then a slide along what stopped it. A quasi-static stand-in for a compliant arm in contact: a
//! hand pressed against a table edge while commanded forward and down moves forward, as a
//! MuJoCo arm under an operational-space controller would, instead of freezing until the
//! command has no component into the obstacle.

use glam::Vec3;

use super::{World, lerp_q};
use crate::sim::kinematics::{self, GRIPPER_TCP_OFFSET};
use crate::sim::pose::Pose;

/// Bisection rounds of the free fraction (1/128 of the step).
const BISECT_ROUNDS: usize = 7;
/// Translation components kept by each slide attempt, in order: along the horizontal plane (a
/// table or shelf top), then along a vertical face pointing along y, along a face pointing along
/// x, and straight up or down.
const SLIDE_MASKS: [Vec3; 4] =
    [Vec3::new(1.0, 1.0, 0.0), Vec3::new(1.0, 0.0, 1.0), Vec3::new(0.0, 1.0, 1.0), Vec3::Z];
/// Shortest slide worth trying, metres.
const MIN_SLIDE: f32 = 1e-4;

/// Where a step's hand motion ends.
pub(super) struct Motion {
    /// The joint configuration reached.
    pub q: [f32; 7],
    /// Fraction (0..1) of the commanded motion executed before anything was hit.
    pub fraction: f32,
    /// Free bodies pushed by the hand, with their displacement.
    pub pushes: Vec<(usize, Vec3)>,
    /// The body that cut the commanded motion short, if any.
    pub blocked_by: Option<usize>,
}

impl World {
    /// Moves from the current joints towards `q_new` (IK of `target_pos`, robot base frame) as far
    /// as collisions allow, then slides the rest of the translation (to `target_pos`) along the
    /// obstacle, keeping the orientation reached.
    /// `old_tcp` is the current TCP pose (world frame).
    pub(super) fn free_motion(&mut self, old_tcp: &Pose, q_new: &[f32; 7], target_pos: Vec3) -> Motion {
        let old_tcp = *old_tcp;
        let q0 = self.q;
        let (fraction, pushes, blocked_by) = match self.motion_feasible(&old_tcp, q_new) {
            Ok(p) => return Motion { q: *q_new, fraction: 1.0, pushes: p, blocked_by: None },
            Err(b) => {
                let (f, p) = self.bisect(&old_tcp, &q0, q_new);
                (f, p, Some(b))
            }
        };
        let q_part = lerp_q(&q0, q_new, fraction);
        let here = kinematics::tcp_pose(&q_part, GRIPPER_TCP_OFFSET);
        let rest = target_pos - here.pos;
        for mask in SLIDE_MASKS {
            let d = rest * mask;
            if d.length() < MIN_SLIDE {
                continue;
            }
            let to = Pose::new(here.pos + d, here.rot);
            let q_slide = self.ik.solve(&q_part, &to, GRIPPER_TCP_OFFSET).q;
            let (f, p) = match self.motion_feasible(&old_tcp, &q_slide) {
                Ok(p) => (1.0, p),
                Err(_) => self.bisect(&old_tcp, &q_part, &q_slide),
            };
            if f > 0.0 {
                return Motion { q: lerp_q(&q_part, &q_slide, f), fraction, pushes: p, blocked_by };
            }
        }
        Motion { q: q_part, fraction, pushes, blocked_by }
    }

    /// The largest feasible fraction of the motion `a -> b` (`a` itself feasible), with its pushes.
    fn bisect(&mut self, old_tcp: &Pose, a: &[f32; 7], b: &[f32; 7]) -> (f32, Vec<(usize, Vec3)>) {
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        let mut pushes = Vec::new();
        for _ in 0..BISECT_ROUNDS {
            let mid = 0.5 * (lo + hi);
            if let Ok(p) = self.motion_feasible(old_tcp, &lerp_q(a, b, mid)) {
                lo = mid;
                pushes = p;
            } else {
                hi = mid;
            }
        }
        (lo, pushes)
    }
}
