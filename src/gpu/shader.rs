//! WGSL sources and pipeline creation inside error scopes.

use super::{Gpu, GpuError};

/// A WGSL file from `shaders/`, embedded in the binary.
#[derive(Clone, Copy, Debug)]
pub struct Shader {
    /// File name under `shaders/`, used in error messages and cache keys.
    pub file: &'static str,
    /// The WGSL source.
    pub source: &'static str,
    /// Constants declared before the source (the kernels' shared prelude,
    /// `ops::PRELUDE`).
    pub prelude: &'static [WgslConst],
}

/// A module-scope WGSL `const` whose value comes from Rust.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WgslConst {
    /// `const NAME: u32 = value;`
    U32(&'static str, u32),
    /// `const NAME: f32 = value;` (the shortest decimal that reads back as
    /// the same f32).
    F32(&'static str, f32),
}

impl WgslConst {
    /// The constant's name.
    pub fn name(&self) -> &'static str {
        match *self {
            Self::U32(name, _) | Self::F32(name, _) => name,
        }
    }
}

impl std::fmt::Display for WgslConst {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::U32(name, v) => write!(f, "const {name}: u32 = {v}u;"),
            Self::F32(name, v) => write!(f, "const {name}: f32 = {v:?}f;"),
        }
    }
}

impl Shader {
    /// The WGSL that is compiled: one line per prelude constant, then the file.
    pub fn wgsl(&self) -> String {
        let mut s = String::new();
        for c in self.prelude {
            s += &format!("{c}\n");
        }
        s + self.source
    }
}

/// Embeds `shaders/<name>` as a [`Shader`], optionally with a prelude of
/// [`WgslConst`]s.
#[macro_export]
macro_rules! shader {
    ($name:literal) => {
        $crate::shader!($name, &[])
    };
    ($name:literal, $prelude:expr) => {
        $crate::gpu::Shader {
            file: $name,
            source: include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/", $name)),
            prelude: $prelude,
        }
    };
}

/// The source with line numbers, appended to compile errors.
fn numbered(source: &str) -> String {
    source
        .lines()
        .enumerate()
        .map(|(i, l)| format!("{:4} | {l}\n", i + 1))
        .collect()
}

impl Gpu {
    /// Compiles `entry` of `shader` with the given `override` constants, once:
    /// later calls with the same key return the cached pipeline.
    ///
    /// Creation runs inside a validation error scope; a failure names the file
    /// and entry point and carries wgpu's message and the numbered source.
    pub fn kernel(
        &self,
        shader: &Shader,
        entry: &str,
        constants: &[(&str, f64)],
    ) -> Result<wgpu::ComputePipeline, GpuError> {
        let key = format!("{}:{entry}:{constants:?}", shader.file);
        let mut cache = self.kernels.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = cache.get(&key) {
            return Ok(p.clone());
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let source = shader.wgsl();
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(shader.file),
                source: wgpu::ShaderSource::Wgsl(source.as_str().into()),
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&key),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Shader {
                file: shader.file,
                entry: entry.to_string(),
                message: format!("{err}\n--- {} ---\n{}", shader.file, numbered(&source)),
            });
        }
        cache.insert(key, pipeline.clone());
        Ok(pipeline)
    }
}
