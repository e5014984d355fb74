//! The compiled stages of a step and the bind group layouts they share.

use super::*;

/// The compiled pipelines, apart from any simulation state (one set per device).
pub struct DemPipelines {
    pub(super) layout0: wgpu::BindGroupLayout,
    pub(super) layout1: wgpu::BindGroupLayout,
    pub(super) tick: wgpu::ComputePipeline,
    pub(super) bin: wgpu::ComputePipeline,
    pub(super) sort_cells: wgpu::ComputePipeline,
    pub(super) neighbors: wgpu::ComputePipeline,
    pub(super) forces: wgpu::ComputePipeline,
    pub(super) integrate: wgpu::ComputePipeline,
    pub(super) pose: wgpu::ComputePipeline,
}

/// Stages of a step, in dispatch order (names of their WGSL files).
pub const STEP_STAGES: [&str; 6] = [
    "dem_tick",
    "dem_bin",
    "dem_sort_cells",
    "dem_neighbors",
    "dem_forces",
    "dem_integrate",
];

impl DemPipelines {
    /// Compile every stage.
    pub fn new(ctx: &GpuContext) -> Result<DemPipelines, DemError> {
        let has = ctx.limits.max_storage_buffers_per_shader_stage;
        if has < STORAGE_BUFFERS {
            return Err(DemError::Limit {
                what: "max_storage_buffers_per_shader_stage".into(),
                needed: u64::from(STORAGE_BUFFERS),
                allowed: u64::from(has),
            });
        }
        let device = &ctx.device;
        let storage = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: false },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        entries.extend((1..=STORAGE_BUFFERS).map(storage));
        let layout0 = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("dem.state"),
            entries: &entries,
        });
        let layout1 = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("dem.indirect"),
            entries: &[storage(0)],
        });
        let pl0 = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("dem"),
            bind_group_layouts: &[Some(&layout0)],
            immediate_size: 0,
        });
        let pl1 = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("dem_tick"),
            bind_group_layouts: &[Some(&layout0), Some(&layout1)],
            immediate_size: 0,
        });
        let make = |stage: &str, entry: &str, layout: &wgpu::PipelineLayout| {
            crate::gpu::shaders::compute_pipeline(device, stage, entry, Some(layout))
        };
        Ok(DemPipelines {
            tick: make("dem_tick", "main", &pl1),
            bin: make("dem_bin", "main", &pl0),
            sort_cells: make("dem_sort_cells", "main", &pl0),
            neighbors: make("dem_neighbors", "main", &pl0),
            forces: make("dem_forces", "main", &pl0),
            integrate: make("dem_integrate", "main", &pl0),
            pose: make("dem_integrate", "pose", &pl0),
            layout0,
            layout1,
        })
    }
}

/// A neighbour-list stage: (name, pipeline, indirect size offset in bytes, direct grid).
pub(super) type RebuildStage<'p> = (&'static str, &'p wgpu::ComputePipeline, u64, (u32, u32));
