//! placeholder while writing
use rand_chacha::ChaCha8Rng;
use super::{expert::Skill, predicates::Predicate, scene::Scene};
use crate::sim::World;
pub const INSTRUCTIONS: [&str; 1] = ["x"];
pub fn goal(_id: usize) -> Vec<Predicate> { vec![] }
pub fn scene(id: usize, rng: &mut ChaCha8Rng) -> Scene { super::goal::scene(id, rng) }
pub fn plan(_id: usize, _w: &World) -> Vec<Skill> { vec![] }
