//! Adapter selection: hardware first, software (lavapipe, llvmpipe) as a fallback, WebGPU or WebGL2
//! in the browser.

fn adapter_options(fallback: bool) -> wgpu::RequestAdapterOptions<'static, 'static> {
    wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: fallback,
        compatible_surface: None,
        apply_limit_buckets: false,
    }
}

fn instance(backends: wgpu::Backends) -> wgpu::InstanceDescriptor {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle().with_env();
    desc.backends = backends;
    desc
}

/// What a [`super::Renderer`] may draw with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BackendChoice {
    /// Natively: a hardware GPU through wgpu when there is one, else the CPU engine (faster than
    /// a software Vulkan or GL driver, and the same pixels on every machine); the `REGEN_RENDERER`
    /// environment variable can override it. In the browser: wgpu on WebGPU, then WebGL2.
    #[default]
    Any,
    /// wgpu on the best adapter, software ones (lavapipe, llvmpipe) included: Vulkan/Metal/DX12,
    /// then GL natively; WebGPU, then WebGL2 in the browser.
    Wgpu,
    /// wgpu on GL only (in the browser: WebGL2).
    Gl,
    /// The built-in CPU rasteriser: no graphics driver needed.
    Cpu,
}

impl BackendChoice {
    /// The choice `REGEN_RENDERER` names: `cpu`, `wgpu`, or `auto` / unset for
    /// [`BackendChoice::Any`] (always `Any` in the browser).
    pub fn from_env() -> crate::error::Result<BackendChoice> {
        #[cfg(not(target_arch = "wasm32"))]
        if let Ok(v) = std::env::var("REGEN_RENDERER") {
            return BackendChoice::from_name(&v).ok_or_else(|| {
                crate::error::Error::InvalidArgument(format!(
                    "REGEN_RENDERER={v}: expected cpu, wgpu or auto"
                ))
            });
        }
        Ok(BackendChoice::Any)
    }

    /// The choice called `name`: `cpu`, `wgpu`, `gl`, or `auto` / empty for [`BackendChoice::Any`].
    pub fn from_name(name: &str) -> Option<BackendChoice> {
        match name.trim() {
            "cpu" => Some(BackendChoice::Cpu),
            "wgpu" => Some(BackendChoice::Wgpu),
            "gl" => Some(BackendChoice::Gl),
            "auto" | "" => Some(BackendChoice::Any),
            _ => None,
        }
    }
}

/// A hardware adapter, if the machine has one (software ones, such as lavapipe, are skipped).
#[cfg(not(target_arch = "wasm32"))]
pub(crate) async fn hardware_adapter() -> Option<wgpu::Adapter> {
    let adapter = native_adapter(BackendChoice::Wgpu).await.ok()?;
    (adapter.get_info().device_type != wgpu::DeviceType::Cpu).then_some(adapter)
}

/// Vulkan (or Metal/DX12) first, GL only when those give nothing; `WGPU_BACKEND` overrides `Any`.
#[cfg(not(target_arch = "wasm32"))]
pub(crate) async fn native_adapter(choice: BackendChoice) -> std::result::Result<wgpu::Adapter, String> {
    let tries = match (choice, wgpu::Backends::from_env()) {
        (BackendChoice::Gl, _) => vec![wgpu::Backends::GL],
        (_, Some(b)) => vec![b],
        (_, None) => vec![wgpu::Backends::PRIMARY, wgpu::Backends::SECONDARY],
    };
    let mut last = String::from("no backend enabled");
    for backends in tries {
        let instance = wgpu::Instance::new(instance(backends));
        for fallback in [false, true] {
            match instance.request_adapter(&adapter_options(fallback)).await {
                Ok(a) => return Ok(a),
                Err(e) => last = format!("{backends:?}: {e}"),
            }
        }
    }
    Err(last)
}

/// WebGPU when the browser has it (and `choice` allows it), else WebGL2 on a 1x1 off-screen canvas
/// (WebGL2 needs a canvas to create an adapter; the surface keeps its context alive). WebGL fences
/// auto-finish so that `device.poll` after a submission delivers the read-back callback.
#[cfg(target_arch = "wasm32")]
pub(crate) async fn web_adapter(
    choice: BackendChoice,
) -> (std::result::Result<wgpu::Adapter, String>, Option<wgpu::Surface<'static>>) {
    let web = |backends| {
        let mut desc = instance(backends);
        desc.backend_options.gl.fence_behavior = wgpu::GlFenceBehavior::AutoFinish;
        desc
    };
    if choice != BackendChoice::Gl {
        let first = web(wgpu::Backends::BROWSER_WEBGPU | wgpu::Backends::GL);
        let instance = wgpu::util::new_instance_with_webgpu_detection(first).await;
        for fallback in [false, true] {
            if let Ok(a) = instance.request_adapter(&adapter_options(fallback)).await {
                return (Ok(a), None);
            }
        }
    }
    // navigator.gpu may exist without a usable adapter: retry on a WebGL-only instance.
    let instance = wgpu::Instance::new(web(wgpu::Backends::GL));
    let canvas = match wgpu::web_sys::OffscreenCanvas::new(1, 1) {
        Ok(c) => c,
        Err(e) => return (Err(format!("no OffscreenCanvas: {e:?}")), None),
    };
    let surface = match instance.create_surface(wgpu::SurfaceTarget::OffscreenCanvas(canvas)) {
        Ok(s) => s,
        Err(e) => return (Err(e.to_string()), None),
    };
    let options =
        wgpu::RequestAdapterOptions { compatible_surface: Some(&surface), ..adapter_options(false) };
    let adapter = instance.request_adapter(&options).await.map_err(|e| e.to_string());
    (adapter, Some(surface))
}

#[cfg(test)]
mod tests {
    use super::BackendChoice;

    #[test]
    fn renderer_names_parse() {
        assert_eq!(BackendChoice::from_name("cpu"), Some(BackendChoice::Cpu));
        assert_eq!(BackendChoice::from_name(" wgpu"), Some(BackendChoice::Wgpu));
        assert_eq!(BackendChoice::from_name("gl"), Some(BackendChoice::Gl));
        assert_eq!(BackendChoice::from_name(""), Some(BackendChoice::Any));
        assert_eq!(BackendChoice::from_name("auto"), Some(BackendChoice::Any));
        assert_eq!(BackendChoice::from_name("vulkan"), None);
    }
}
