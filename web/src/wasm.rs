//! The `#[wasm_bindgen]` surface the page's Web Worker calls (wasm32 only). Everything it does is in
//! [`crate::session`]; this module converts to and from JavaScript (JSON strings, byte arrays).
//!
//! The worker drives one [`Demo`] and awaits each call before the next, so the state taken out of
//! the `RefCell` across an `await` is never asked for twice.

use std::cell::RefCell;
use std::rc::Rc;

use regen_core::render::{BackendChoice, Renderer};
use regen_core::wam::CandleWam;
use wasm_bindgen::prelude::*;

use crate::session::{Grounded, RunSettings, Session, build_seed, grounded_rgb, imagined_rgb};

#[wasm_bindgen]
extern "C" {
    #[wasm_bindgen(js_namespace = console, js_name = error)]
    fn console_error(message: &str);
}

/// Panics print their message on the console (a wasm trap only says "unreachable").
fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::panic::set_hook(Box::new(|info| console_error(&format!("regen-web panicked: {info}"))))
    });
}

pub(crate) fn js(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

#[derive(Default)]
struct State {
    renderer: Option<Renderer>,
    model: Option<CandleWam>,
    session: Option<Session>,
    grounded: Option<Grounded>,
}

/// The demo's state in the worker: a renderer, a model, the current run and its grounding.
#[wasm_bindgen]
pub struct Demo {
    state: Rc<RefCell<State>>,
}

fn renderer_of(state: &Rc<RefCell<State>>) -> Result<Renderer, JsError> {
    state.borrow_mut().renderer.take().ok_or_else(|| js("the renderer is busy or missing"))
}

/// The pickers' catalog of `index` (the JSON of `index.json`): see [`crate::catalog`].
#[wasm_bindgen]
pub fn catalog(index: &str) -> Result<String, JsError> {
    crate::catalog(index).map(|c| c.to_string()).map_err(js)
}

#[wasm_bindgen]
impl Demo {
    /// Opens the renderer at `res` pixels: WebGPU when the browser has an adapter, else WebGL2
    /// (always WebGL2 with `webgl2_only`).
    pub async fn create(res: u32, webgl2_only: bool) -> Result<Demo, JsError> {
        install_panic_hook();
        let choice = if webgl2_only { BackendChoice::Gl } else { BackendChoice::Any };
        let renderer = Renderer::with_backend(res, choice).await.map_err(js)?;
        Ok(Demo { state: Rc::new(RefCell::new(State { renderer: Some(renderer), ..State::default() })) })
    }

    /// The backend, `"WebGPU"` or `"WebGL2"`, and the adapter, e.g. `"WebGL2: ANGLE (...) (gl)"`.
    pub fn backend(&self) -> String {
        let s = self.state.borrow();
        let Some(r) = s.renderer.as_ref() else { return String::new() };
        let kind = if r.backend_name() == "webgpu" { "WebGPU" } else { "WebGL2" };
        format!("{kind}: {}", r.adapter_info())
    }

    /// Whether this module runs wasm SIMD (simd128): built with it, and its GEMM dispatching to
    /// gemm's simd128 micro-kernels ([`regen_core::wam::wasm_simd_gemm`]).
    pub fn simd() -> bool {
        regen_core::wam::wasm_simd_gemm()
    }

    /// Which of `web/build.sh`'s two modules this is: `"relaxed-simd"` (fused products with
    /// relaxed-SIMD FMAs, [`regen_core::wam::wasm_relaxed_simd`]) or `"simd128"` (the fallback for
    /// engines without relaxed SIMD); `"scalar"` for a build without simd128.
    pub fn wasm_module() -> String {
        let name = if regen_core::wam::wasm_relaxed_simd() {
            "relaxed-simd"
        } else if cfg!(target_feature = "simd128") {
            "simd128"
        } else {
            "scalar"
        };
        name.into()
    }

    /// Loads a model from its two files' bytes (`regen train`'s `.safetensors` and `.json`); the
    /// JSON answer is `{"res": 64, "params": ...}`.
    pub fn load_model(&self, safetensors: &[u8], config_json: &str) -> Result<String, JsError> {
        let model = CandleWam::from_bytes(safetensors, config_json).map_err(js)?;
        let renderer_res = self.state.borrow().renderer.as_ref().map(Renderer::res);
        if renderer_res.is_some_and(|r| r != model.resolution()) {
            return Err(js(format!(
                "the model sees {0}x{0} frames but the renderer draws {1}x{1}",
                model.resolution(),
                renderer_res.unwrap_or(0)
            )));
        }
        let answer =
            serde_json::json!({ "res": model.resolution(), "params": model.num_params().unwrap_or(0) });
        let mut s = self.state.borrow_mut();
        s.model = Some(model);
        s.session = None;
        s.grounded = None;
        Ok(answer.to_string())
    }

    /// Starts a run of `settings` (JSON of [`RunSettings`]): builds and renders its seed.
    pub async fn start(&self, settings: String) -> Result<(), JsError> {
        let settings: RunSettings = serde_json::from_str(&settings).map_err(js)?;
        let mut renderer = renderer_of(&self.state)?;
        let seed = build_seed(&settings, &mut renderer).await;
        let mut s = self.state.borrow_mut();
        s.renderer = Some(renderer);
        let model = s.model.as_ref().ok_or_else(|| js("no model is loaded"))?;
        let session = Session::new(model, settings, seed.map_err(js)?).map_err(js)?;
        s.session = Some(session);
        s.grounded = None;
        Ok(())
    }

    /// Imagines the next block; `false` once the trajectory has ended.
    pub fn step_block(&self) -> Result<bool, JsError> {
        let mut s = self.state.borrow_mut();
        let State { model, session, .. } = &mut *s;
        let (Some(model), Some(session)) = (model.as_ref(), session.as_mut()) else {
            return Err(js("no run is started"));
        };
        session.step_block(model).map_err(js)
    }

    /// The run so far as JSON: `{"steps", "done", "stop", "values"}`.
    pub fn status(&self) -> Result<String, JsError> {
        let s = self.state.borrow();
        let session = s.session.as_ref().ok_or_else(|| js("no run is started"))?;
        let answer = serde_json::json!({
            "steps": session.trajectory().len(),
            "done": session.is_done(),
            "stop": session.stop(),
            "values": session.values(),
            "firstActions": session.trajectory().steps.iter().take(regen_core::wam::CHUNK).map(|st| st.action).collect::<Vec<_>>(),
        });
        Ok(answer.to_string())
    }

    /// RGB bytes of the imagined input frames of steps `from..to`, agentview then wrist per step.
    pub fn imagined_frames(&self, from: usize, to: usize) -> Result<Vec<u8>, JsError> {
        let s = self.state.borrow();
        let session = s.session.as_ref().ok_or_else(|| js("no run is started"))?;
        Ok(imagined_rgb(session.trajectory(), from, to))
    }

    /// Re-executes the imagined actions in the simulator and renders them; answers JSON
    /// `{"success", "successStep", "steps", "psnr", "psnrPerStep", "firstFrameIsSeed", "seededFrom"}`.
    pub async fn ground(&self) -> Result<String, JsError> {
        let session = self.state.borrow_mut().session.take().ok_or_else(|| js("no run is started"))?;
        let renderer = renderer_of(&self.state);
        let grounded = match renderer {
            Ok(mut r) => {
                let g = session.ground(&mut r).await;
                self.state.borrow_mut().renderer = Some(r);
                g.map_err(js)
            }
            Err(e) => Err(e),
        };
        let mut s = self.state.borrow_mut();
        s.session = Some(session);
        let g = grounded?;
        let answer = serde_json::json!({
            "success": g.success_step.is_some(),
            "successStep": g.success_step,
            "steps": g.frames.len(),
            "psnr": g.imagined_psnr(),
            "psnrPerStep": g.psnr_per_step,
            "firstFrameIsSeed": g.first_frame_is_seed,
            "seededFrom": g.seeded_from,
            "sameScene": g.same_scene,
        });
        s.grounded = Some(g);
        Ok(answer.to_string())
    }

    /// RGB bytes of the grounded frames of steps `from..to`, agentview then wrist per step.
    pub fn grounded_frames(&self, from: usize, to: usize) -> Result<Vec<u8>, JsError> {
        let s = self.state.borrow();
        let g = s.grounded.as_ref().ok_or_else(|| js("the run is not grounded yet"))?;
        Ok(grounded_rgb(g, from, to))
    }

    /// The imagined trajectory as a `pseudo` episode MCAP.
    pub fn mcap(&self) -> Result<Vec<u8>, JsError> {
        let s = self.state.borrow();
        let session = s.session.as_ref().ok_or_else(|| js("no run is started"))?;
        session.episode_mcap().map_err(js)
    }
}
