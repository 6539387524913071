//! The `#[wasm_bindgen]` surface of the side-by-side benchmark against onnxruntime-web
//! (`web/tests/bench_vs_ort.sh`): one prediction on fixed inputs
//! ([`regen_core::wam::FixedPrediction`], `regen bench parity`'s dump), run as often as the page
//! asks, its outputs handed back for the comparison with the ONNX export of the PyTorch twin.

use regen_core::wam::{CandleWam, FixedPrediction};
use wasm_bindgen::prelude::*;

use crate::wasm::js;

/// A model and the fixed inputs of one prediction.
#[wasm_bindgen]
pub struct Peer {
    model: CandleWam,
    fixed: FixedPrediction,
    frames: Vec<f32>,
}

#[wasm_bindgen]
impl Peer {
    /// Loads the model from its two files' bytes and the inputs from `inputs.safetensors`' bytes;
    /// a run integrates `steps` Euler steps.
    #[wasm_bindgen(constructor)]
    pub fn new(safetensors: &[u8], config_json: &str, inputs: &[u8], steps: usize) -> Result<Peer, JsError> {
        let model = CandleWam::from_bytes(safetensors, config_json).map_err(js)?;
        let fixed = FixedPrediction::from_safetensors(inputs, steps, model.device()).map_err(js)?;
        Ok(Peer { model, fixed, frames: Vec::new() })
    }

    /// Rows of the batch.
    pub fn batch(&self) -> usize {
        self.fixed.batch()
    }

    /// Imagined steps one prediction stands for in the page's generator (its loop's stride: the
    /// chunk loop records all H actions of a chunk), the factor from predictions/s to steps/s.
    pub fn steps_per_prediction() -> usize {
        crate::session::RunSettings::defaults(regen_core::suites::Suite::Object).feedback.stride()
    }

    /// Runs the prediction once: the flat predictions `[B, F]`, row-major (the decoded frames are
    /// kept for [`Peer::frames`]).
    pub fn run(&mut self) -> Result<Vec<f32>, JsError> {
        let out = self.fixed.run(&self.model).map_err(js)?;
        self.frames = out.frames.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(js)?;
        out.sample.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(js)
    }

    /// The decoded frames `[2B, 3, R, R]` of the last run, row-major (empty before the first).
    pub fn frames(&self) -> Vec<f32> {
        self.frames.clone()
    }
}
