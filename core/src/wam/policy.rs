//! The narrowest robot-policy interface: observations and instructions in, action chunks out.
//!
//! [`super::WorldActionModel`] extends it with the imagined future and the value; a scripted expert,
//! a keyboard or a remote controller that only acts implements [`Policy`] alone, and anything that
//! only needs actions (the xArm bridge, recording) takes a `&dyn Policy`.

use super::{ACTION_DIM, PredictOptions, Prediction};
use crate::data::Observation;
use crate::error::Result;

/// One action chunk, and the policy's estimate of task progress where it has one.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionChunk {
    /// Actions in the simulator's action space ([-1, 1]^7), first to execute first.
    pub actions: Vec<[f32; ACTION_DIM]>,
    /// Task progress in [0, 1] (`None`: the policy does not estimate it).
    pub value: Option<f32>,
}

impl From<Prediction> for ActionChunk {
    fn from(p: Prediction) -> ActionChunk {
        ActionChunk { actions: p.actions, value: Some(p.value) }
    }
}

/// A policy: from (cameras, proprio, instruction) to an action chunk.
pub trait Policy {
    /// Square image side the policy expects.
    fn resolution(&self) -> u32;

    /// One chunk per (observation, instruction) row; row `i`'s randomness comes from `seeds[i]`
    /// alone (`opts.seed` is ignored), so a row does not depend on the rest of the batch.
    fn act(
        &self,
        obs: &[Observation],
        instructions: &[&str],
        opts: &PredictOptions,
        seeds: &[u64],
    ) -> Result<Vec<ActionChunk>>;
}

/// [`Policy::act`] of a [`super::WorldActionModel`]: its predictions without the futures.
pub fn act_by_predicting<M: super::WorldActionModel + ?Sized>(
    model: &M,
    obs: &[Observation],
    instructions: &[&str],
    opts: &PredictOptions,
    seeds: &[u64],
) -> Result<Vec<ActionChunk>> {
    Ok(model.predict_rows(obs, instructions, opts, seeds)?.into_iter().map(ActionChunk::from).collect())
}
