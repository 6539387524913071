//! The eight methods of the paper's table as [`ContinualStrategy`] plugins, and
//! [`Strategy::plugin`], which makes the one a [`Strategy`] names.

mod ewc;
mod finetune;
mod generative;
mod packnet;
mod replay;

use std::collections::HashMap;

use candle_core::Tensor;

pub use self::ewc::EwcMethod;
pub use self::finetune::{SeqFt, SeqLora};
pub use self::generative::GenerativeReplay;
pub use self::packnet::PackNetMethod;
pub use self::replay::{ExperienceReplay, RolloutReplay};
use super::config::ContinualConfig;
use super::plugin::ContinualStrategy;
use super::{Ewc, PackNet, Strategy};
use crate::error::Result;
use crate::regen::FeedbackLoop;
use crate::wam::CandleWam;

impl Strategy {
    /// This method's plugin for a run with `config`. `saved` is the state the previous stage kept
    /// ([`ContinualStrategy::state_tensors`]; `None` before the first stage); PackNet reads the
    /// shapes of `model` (the previous stage's).
    pub fn plugin(
        self,
        config: &ContinualConfig,
        model: &CandleWam,
        saved: Option<HashMap<String, Tensor>>,
    ) -> Result<Box<dyn ContinualStrategy>> {
        Ok(match self {
            Strategy::SeqFt => Box::new(SeqFt),
            Strategy::SeqLora => Box::new(SeqLora),
            Strategy::Ewc => Box::new(EwcMethod::new(match saved {
                Some(t) => Ewc::from_tensors(config.ewc, t)?,
                None => Ewc::new(config.ewc),
            })),
            Strategy::PackNet => Box::new(PackNetMethod::new(match &saved {
                Some(t) => PackNet::from_tensors(model, t)?,
                None => PackNet::new(model)?,
            })),
            Strategy::Er => Box::new(ExperienceReplay),
            Strategy::Rar => Box::new(RolloutReplay),
            Strategy::Regen => Box::new(GenerativeReplay { dagger: false, feedback: FeedbackLoop::Paper }),
            Strategy::RegenDagger => {
                Box::new(GenerativeReplay { dagger: true, feedback: FeedbackLoop::Paper })
            }
            Strategy::RegenChunk => {
                Box::new(GenerativeReplay { dagger: false, feedback: FeedbackLoop::Chunk })
            }
        })
    }
}
