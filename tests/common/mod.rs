//! Shared helpers of the integration tests.
#![allow(dead_code)]

use gpudem::gpu::GpuContext;

/// The GPU context for a GPU test. Without an adapter the test is skipped (returns `None`)
/// on a developer machine, and FAILS under `CI=true`, where `.ci/run` installs Mesa's
/// software Vulkan driver. Under CI the backend must also be Vulkan: wgpu silently falls
/// back to GL when no Vulkan driver is installed, which would hide a broken CI setup.
pub fn gpu_or_skip(test: &str) -> Option<GpuContext> {
    let ci = std::env::var("CI").map(|v| v == "true").unwrap_or(false);
    match GpuContext::new(None) {
        Ok(ctx) => {
            if ci && ctx.info.backend != wgpu::Backend::Vulkan {
                panic!(
                    "{test}: CI=true expects a Vulkan adapter (lavapipe), got {}",
                    ctx.describe()
                );
            }
            eprintln!("{test}: on {}", ctx.describe());
            Some(ctx)
        }
        Err(e) if ci => panic!("{test}: CI=true and no GPU adapter: {e}"),
        Err(e) => {
            eprintln!("{test}: SKIPPED, no GPU adapter: {e}");
            None
        }
    }
}
