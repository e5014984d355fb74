//! GPU runner of `shaders/law_table.wgsl`: the shared WGSL contact law on a table of
//! independent cases, for the kernel-level check against [`crate::physics::contact`].

use super::context::GpuContext;
use super::shaders::compute_pipeline;
use crate::config::{RollingModel, RollingRadius, TangentialLimit};
use crate::physics::contact::{ContactHistory, ContactInput, LawOptions, PairParams};
use bytemuck::{Pod, Zeroable};
use glam::{Vec3, Vec4};
use wgpu::util::DeviceExt;

/// Uniform parameters of the `law_table` stage. WGSL twin: `LawTableParams` in
/// `shaders/law_table.wgsl` (16 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct LawTableParams {
    /// Cases.
    pub count: u32,
    /// Workgroups along x of the dispatch (set by the runner).
    pub grid_x: u32,
    /// Padding to 16 bytes.
    pub _pad: [u32; 2],
}

/// One case of the table: the law's input, pair, options and history.
#[derive(Debug, Clone, Copy)]
pub struct LawCase {
    /// Geometry and motion (`radius2` = infinity for a wall, as on the CPU; the GPU's
    /// wall sentinel, a negative radius, is written by [`evaluate`]).
    pub input: ContactInput,
    /// Pair parameters (with mu_r and cohesion).
    pub pair: PairParams,
    /// Law options.
    pub options: LawOptions,
    /// History before the step.
    pub history: ContactHistory,
}

/// What the WGSL law returned for one case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawResult {
    /// Force on body 1, N.
    pub force: Vec3,
    /// Rolling torque on body 1, N m.
    pub rolling: Vec3,
    /// Updated history.
    pub history: ContactHistory,
}

/// Evaluate the WGSL law on every case (one dispatch, one readback).
pub fn evaluate(ctx: &GpuContext, cases: &[LawCase]) -> Vec<LawResult> {
    if cases.is_empty() {
        return Vec::new();
    }
    let device = &ctx.device;
    let grid = ctx.dispatch_grid(cases.len() as u32);
    let params = LawTableParams {
        count: cases.len() as u32,
        grid_x: grid.0,
        _pad: [0; 2],
    };
    let mut data: Vec<Vec4> = Vec::with_capacity(9 * cases.len());
    for c in cases {
        let i = &c.input;
        let r2 = if i.radius2.is_finite() {
            i.radius2
        } else {
            -1.0
        };
        data.push(i.normal.extend(i.overlap));
        data.push(i.v_rel.extend(i.r_eff));
        data.push(i.w_rel.extend(i.m_eff));
        data.push(Vec4::new(i.lever1, i.radius1, r2, i.dt));
        data.push(
            c.history
                .tangential
                .extend(if c.options.rolling_torsion { 1.0 } else { 0.0 }),
        );
        data.push(Vec4::new(
            c.pair.e_star,
            c.pair.g_star,
            c.pair.beta,
            c.pair.mu_s,
        ));
        data.push(Vec4::new(
            c.pair.mu_r,
            c.pair.cohesion,
            match c.options.rolling_radius {
                RollingRadius::ContactDistance => 0.0,
                RollingRadius::EffectiveRadius => 1.0,
            },
            if c.options.clamp_attractive { 1.0 } else { 0.0 },
        ));
        data.push(c.history.rolling.extend(match c.options.rolling_model {
            RollingModel::ConstantDirectionalTorque => 0.0,
            RollingModel::ElasticPlasticSpringDashpot => 1.0,
        }));
        data.push(Vec4::new(
            match c.options.tangential_limit {
                TangentialLimit::SpringAndDamping => 0.0,
                TangentialLimit::Spring => 1.0,
            },
            c.options.rolling_damping,
            0.0,
            0.0,
        ));
    }
    let pipeline = compute_pipeline(device, "law_table", "main", None);
    let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("law_table.params"),
        contents: bytemuck::bytes_of(&params),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let input = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("law_table.cases"),
        contents: bytemuck::cast_slice(&data),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let output = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("law_table.results"),
        size: (4 * cases.len() * std::mem::size_of::<Vec4>()) as u64,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("law_table"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: input.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: output.as_entire_binding(),
            },
        ],
    });
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("law_table"),
    });
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("law_table"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups(grid.0, grid.1, 1);
    }
    ctx.queue.submit([enc.finish()]);
    let out = super::read_buffer::<Vec4>(ctx, &output, 4 * cases.len());
    out.chunks(4)
        .map(|r| LawResult {
            force: r[0].truncate(),
            rolling: r[1].truncate(),
            history: ContactHistory {
                tangential: r[2].truncate(),
                rolling: r[3].truncate(),
            },
        })
        .collect()
}
