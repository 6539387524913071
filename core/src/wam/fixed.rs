//! One prediction on fixed tensors: the unit of work that a second implementation of the network
//! (the PyTorch twin, its ONNX export run by onnxruntime) computes on exactly the same inputs, so
//! that outputs can be compared to a tolerance and speeds side by side.
//!
//! The inputs are the prediction tensors of `regen bench parity`'s `inputs.safetensors`: `images`
//! `[2B, 3, R, R]` in [0, 1] (agentview, wrist per row), `pred_proprio` `[B, 9]` (normalised),
//! `pred_text` `[B, text_dim]` and `noise` `[B, F]`. A run encodes the images, integrates the flow
//! with `steps` Euler steps from the noise and decodes the predicted frames, as
//! [`CandleWam`]'s `predict` does after it has turned observations into tensors.

use candle_core::{Device, Tensor};

use super::model::CandleWam;
use crate::error::{Error, Result};

/// Fixed inputs of one batched prediction (see the module doc).
#[derive(Clone, Debug)]
pub struct FixedPrediction {
    /// `[2B, 3, R, R]` images in [0, 1], agentview then wrist per row.
    pub images: Tensor,
    /// `[B, 9]` normalised proprio.
    pub proprio: Tensor,
    /// `[B, text_dim]` instruction features.
    pub text: Tensor,
    /// `[B, F]` initial noise of the flow.
    pub noise: Tensor,
    /// Euler steps.
    pub steps: usize,
}

/// What a [`FixedPrediction`] computes.
#[derive(Clone, Debug)]
pub struct FixedOutput {
    /// The flat predictions `[B, F]` (action chunk, future latents, proprio, value; normalised).
    pub sample: Tensor,
    /// The decoded future frames `[2B, 3, R, R]` in (0, 1).
    pub frames: Tensor,
}

impl FixedPrediction {
    /// Reads the inputs from the bytes of a safetensors file holding `images`, `pred_proprio`,
    /// `pred_text` and `noise` (`regen bench parity`'s `inputs.safetensors`).
    pub fn from_safetensors(bytes: &[u8], steps: usize, device: &Device) -> Result<FixedPrediction> {
        let mut t = candle_core::safetensors::load_buffer(bytes, device)?;
        let mut take = |name: &str| {
            t.remove(name)
                .ok_or_else(|| Error::InvalidArgument(format!("the inputs have no tensor `{name}`")))
        };
        Ok(FixedPrediction {
            images: take("images")?,
            proprio: take("pred_proprio")?,
            text: take("pred_text")?,
            noise: take("noise")?,
            steps: steps.max(1),
        })
    }

    /// Rows of the batch.
    pub fn batch(&self) -> usize {
        self.noise.dims().first().copied().unwrap_or(0)
    }

    /// Runs the prediction with `model`; an error names a shape that does not fit the model.
    pub fn run(&self, model: &CandleWam) -> Result<FixedOutput> {
        let f = model.dit().layout().len();
        if self.noise.dims() != [self.batch(), f] {
            return Err(Error::InvalidArgument(format!(
                "noise {:?} does not fit the model's {f} flat entries",
                self.noise.dims()
            )));
        }
        let cond = model.condition_of_tensors(&self.images, self.proprio.clone(), self.text.clone())?;
        let sample = model.integrate(&cond, self.noise.clone(), self.steps)?;
        let frames = model.decode_sample(&cond, &sample)?;
        Ok(FixedOutput { sample, frames })
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor};

    use super::FixedPrediction;
    use crate::data::Observation;
    use crate::wam::tests_model::{episode, tiny_model};
    use crate::wam::tokenizer::images_to_tensor;

    fn bytes(tensors: &[(&str, &Tensor)]) -> Vec<u8> {
        safetensors::serialize(tensors.iter().map(|(k, v)| (*k, *v)), None).unwrap()
    }

    #[test]
    fn a_fixed_prediction_is_the_models_prediction_on_the_same_tensors() {
        let eps = [episode(10, 0, true, 32), episode(10, 1, true, 32)];
        let model = tiny_model(&eps.iter().collect::<Vec<_>>());
        let obs: Vec<Observation> = [&eps[0].steps[2], &eps[1].steps[7]].map(|s| s.obs.clone()).into();
        let instr = ["put the bowl on the plate", "open the drawer"];
        let cond = model.condition_of(&obs, &instr).unwrap();
        let images: Vec<_> = obs.iter().flat_map(|o| [o.agentview.clone(), o.wrist.clone()]).collect();
        let images = images_to_tensor(&images, &Device::Cpu).unwrap();
        let f = model.dit().layout().len();
        let noise = Tensor::randn(0f32, 1f32, (2, f), &Device::Cpu).unwrap();
        let want = model.integrate(&cond, noise.clone(), 3).unwrap();
        let want_frames = model.decode_sample(&cond, &want).unwrap();

        let file = bytes(&[
            ("images", &images),
            ("pred_proprio", &cond.proprio),
            ("pred_text", &cond.text),
            ("noise", &noise),
        ]);
        let fixed = FixedPrediction::from_safetensors(&file, 3, &Device::Cpu).unwrap();
        assert_eq!(fixed.batch(), 2);
        let out = fixed.run(&model).unwrap();
        let diff = |a: &Tensor, b: &Tensor| {
            (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
        };
        assert_eq!(diff(&out.sample, &want), 0.0);
        assert_eq!(diff(&out.frames, &want_frames), 0.0);
        assert_eq!(out.frames.dims(), [4, 3, 32, 32]);

        // A missing tensor and shapes that do not fit the model are errors, not panics.
        let missing = bytes(&[("images", &images), ("pred_proprio", &cond.proprio), ("noise", &noise)]);
        let e = FixedPrediction::from_safetensors(&missing, 3, &Device::Cpu).unwrap_err();
        assert!(e.to_string().contains("pred_text"), "{e}");
        let short = FixedPrediction { noise: noise.narrow(1, 0, f - 1).unwrap(), ..fixed.clone() };
        assert!(short.run(&model).unwrap_err().to_string().contains("flat entries"));
        let one_camera = FixedPrediction { images: images.narrow(0, 0, 2).unwrap(), ..fixed };
        assert!(one_camera.run(&model).unwrap_err().to_string().contains("images"));
    }
}
