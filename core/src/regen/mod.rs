//! Recurrent Generative Replay: pseudo-trajectory generation (paper Algorithm 1, Eq. (2)).
//!
//! For each previous task `i` (instruction `l_i`) and replay `n` — one [`Chain`] — the WAM is
//! seeded with H = [`CHUNK`] real frames ([`Seed`]: a current-task demonstration's first H
//! observations, or for ReGen-dagger a rendered initial scene of task `i` itself, [`dagger_seeds`]).
//! At step `t` the model input is the seed's `o_t` for `t < H`, and for `t >= H` the observation
//! (both images and proprio) the model predicted at step `t - H`. Every step queries the WAM with
//! `l_i` and records (o_in_t, first action of the chunk, value). A chain stops at `t_max` or as soon
//! as the last `window` values all exceed `threshold` and one of them reaches `reach` (paper: 3,
//! 0.99, 1.0); the step that completes the window is part of the trajectory.
//!
//! - [`generate`]: block-wise and batched over all chains (the fast path), a loop over
//!   [`Generator::step`] (one block per call, for callers that stream or cancel);
//! - [`generate_naive`]: the literal step-by-step loop, one chain at a time (the reference);
//! - both give identical trajectories: the noise of sample `k` of step `t` of a chain comes from
//!   [`step_seed`]`(base, task, replay, t, k)` only, through [`WorldActionModel::predict_rows`];
//! - two feedback loops ([`FeedbackLoop`]): the paper's (query every step, record the chunk's first
//!   action, feed back the frame predicted H steps earlier) and the chunk-consistent one (one query
//!   per H-step block, record all H actions, feed back the predicted outcome of exactly those);
//! - optional best-of-N: N samples per step, the highest-valued kept ([`GenerateConfig::best_of`]);
//! - [`generate_rendered`]: the control whose fed-back frames are the simulator's renders of the
//!   recorded actions (the ceiling a perfect world model would give);
//! - [`PseudoTrajectory::to_episode`] turns a trajectory into a `pseudo` [`crate::data::Episode`],
//!   [`GenerateSummary`] counts them;
//! - [`ground`] re-executes trajectories in the simulator ([`GroundedReport`]);
//!   [`block_residuals`] and [`Consistency`] ask the same of a chunk-loop trajectory without it
//!   (its imagined hand against the motion its own actions command).
//!
//! Which seed a chain uses is [`plan_chains`]'s documented rule ([`SeedPolicy`]).
//!
//! [`WorldActionModel::predict_rows`]: crate::wam::WorldActionModel::predict_rows
//! [`CHUNK`]: crate::wam::CHUNK

mod config;
mod consistency;
mod generate;
mod grounded;
mod naive;
mod rendered;
mod seeds;
mod trajectory;

#[cfg(test)]
mod tests;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests_grounded;

pub use config::{
    DEFAULT_MAX_BATCH, DEFAULT_REACH, DEFAULT_REPLAYS, DEFAULT_T_MAX, DEFAULT_THRESHOLD, DEFAULT_WINDOW,
    FeedbackLoop, GenerateConfig, RECOMMENDED_FLOW_STEPS, RECOMMENDED_TEMPERATURE, Termination, clean_value,
    terminates,
};
pub use consistency::{Consistency, DEFAULT_MAX_RESIDUAL, ScreenedTrajectory, block_residuals};
pub use generate::{GenerateProgress, Generator, generate};
#[cfg(not(target_arch = "wasm32"))]
pub use grounded::ground_blocking;
pub use grounded::{
    CurvePoint, DIVERGE_M, GroundedReport, GroundedTrajectory, Reexecution, SeededFrom, StepCheck,
    TaskGrounded, ground, ground_one, grounding_world, reexecute, reexecute_in, report, same_scene,
    seed_world,
};
pub use naive::generate_naive;
pub use rendered::generate_rendered;
#[cfg(not(target_arch = "wasm32"))]
pub use rendered::generate_rendered_blocking;
#[cfg(not(target_arch = "wasm32"))]
pub use seeds::dagger_seeds_blocking;
pub use seeds::{
    Chain, Seed, SeedOrigin, SeedPolicy, check_seed_phases, dagger_seeds, phase_seeds, plan_chains, step_seed,
};
pub use trajectory::{GenerateSummary, PseudoStep, PseudoTrajectory, TaskGenerated};
