//! WGSL sources, embedded at build time, with one include mechanism.
//!
//! A line `//!include shared/<file>.wgsl` in a stage is replaced by that shared file (once
//! per stage, even if several includes ask for it), so shared structs and maths live in
//! `shaders/shared/` and are never pasted twice.

/// Shared WGSL files, by path relative to `shaders/`.
const SHARED: &[(&str, &str)] = &[
    (
        "shared/index.wgsl",
        include_str!("../../shaders/shared/index.wgsl"),
    ),
    (
        "shared/dem.wgsl",
        include_str!("../../shaders/shared/dem.wgsl"),
    ),
    (
        "shared/quat.wgsl",
        include_str!("../../shaders/shared/quat.wgsl"),
    ),
    (
        "shared/contact.wgsl",
        include_str!("../../shaders/shared/contact.wgsl"),
    ),
    (
        "shared/walls.wgsl",
        include_str!("../../shaders/shared/walls.wgsl"),
    ),
    (
        "shared/mesh.wgsl",
        include_str!("../../shaders/shared/mesh.wgsl"),
    ),
];

/// Stage files, by stage name.
pub const STAGES: &[(&str, &str)] = &[
    ("free_fall", include_str!("../../shaders/free_fall.wgsl")),
    ("dem_tick", include_str!("../../shaders/dem_tick.wgsl")),
    ("dem_bin", include_str!("../../shaders/dem_bin.wgsl")),
    (
        "dem_sort_cells",
        include_str!("../../shaders/dem_sort_cells.wgsl"),
    ),
    (
        "dem_neighbors",
        include_str!("../../shaders/dem_neighbors.wgsl"),
    ),
    ("dem_forces", include_str!("../../shaders/dem_forces.wgsl")),
    (
        "dem_integrate",
        include_str!("../../shaders/dem_integrate.wgsl"),
    ),
    ("law_table", include_str!("../../shaders/law_table.wgsl")),
];

/// The assembled source of a stage, includes resolved. Panics on an unknown stage or
/// include: both are fixed at compile time and covered by the shader validation test.
pub fn stage_source(name: &str) -> String {
    let (_, text) = STAGES
        .iter()
        .find(|(n, _)| *n == name)
        .unwrap_or_else(|| panic!("unknown WGSL stage {name:?}"));
    let mut included: Vec<&str> = Vec::new();
    let mut out = String::new();
    for line in text.lines() {
        if let Some(path) = line.trim().strip_prefix("//!include ") {
            let path = path.trim();
            if !included.contains(&path) {
                let (_, shared) = SHARED
                    .iter()
                    .find(|(p, _)| *p == path)
                    .unwrap_or_else(|| panic!("stage {name:?} includes unknown {path:?}"));
                out.push_str(shared);
                out.push('\n');
                included.push(path);
            }
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// The compute pipeline of `entry` in stage `stage` (its assembled source), with `layout`,
/// or the layout wgpu derives from the shader when None.
pub fn compute_pipeline(
    device: &wgpu::Device,
    stage: &str,
    entry: &str,
    layout: Option<&wgpu::PipelineLayout>,
) -> wgpu::ComputePipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(stage),
        source: wgpu::ShaderSource::Wgsl(stage_source(stage).into()),
    });
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(stage),
        layout,
        module: &module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    })
}
