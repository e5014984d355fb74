//! GPU runner of `shaders/free_fall.wgsl`. State stays in storage buffers between steps;
//! many steps are encoded per submission and the state is read back once, at the end.

use super::context::GpuContext;
use super::shaders::compute_pipeline;
use bytemuck::{Pod, Zeroable};
use glam::Vec4;
use wgpu::util::DeviceExt;

/// Uniform parameters of the `free_fall` stage. WGSL twin: `FreeFallParams` in
/// `shaders/free_fall.wgsl` (32 bytes; offsets checked against naga in `tests/`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct FreeFallParams {
    /// Gravitational acceleration, m/s^2.
    pub gravity: [f32; 3],
    /// Time step, s.
    pub dt: f32,
    /// Number of spheres.
    pub count: u32,
    /// Workgroups along x of the dispatch (set by the runner).
    pub grid_x: u32,
    /// Padding to the WGSL struct's 16-byte alignment.
    pub _pad: [u32; 2],
}

/// Steps encoded per queue submission: amortises the ~130 us submit cost measured on
/// lavapipe while keeping a submission short enough not to trip driver watchdogs.
pub const STEPS_PER_SUBMIT: u32 = 200;

/// Free spheres on the GPU.
pub struct FreeFallGpu<'a> {
    ctx: &'a GpuContext,
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    positions: wgpu::Buffer,
    velocities: wgpu::Buffer,
    grid: (u32, u32),
    count: usize,
}

impl<'a> FreeFallGpu<'a> {
    /// Upload the state once.
    pub fn new(
        ctx: &'a GpuContext,
        mut params: FreeFallParams,
        positions: &[Vec4],
        velocities: &[Vec4],
    ) -> Self {
        assert_eq!(positions.len(), velocities.len());
        assert_eq!(params.count as usize, positions.len());
        let device = &ctx.device;
        let grid = ctx.dispatch_grid(params.count);
        params.grid_x = grid.0;
        let pipeline = compute_pipeline(device, "free_fall", "main", None);
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("free_fall.params"),
            contents: bytemuck::bytes_of(&params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let storage = |label, data: &[Vec4]| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::cast_slice(data),
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            })
        };
        let pos_buf = storage("positions", positions);
        let vel_buf = storage("velocities", velocities);
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("free_fall"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: uniform.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: pos_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: vel_buf.as_entire_binding(),
                },
            ],
        });
        FreeFallGpu {
            ctx,
            pipeline,
            bind_group,
            positions: pos_buf,
            velocities: vel_buf,
            grid,
            count: positions.len(),
        }
    }

    /// Advance `steps` steps without any readback.
    pub fn step(&mut self, steps: u32) {
        let mut left = steps;
        while left > 0 {
            let n = left.min(STEPS_PER_SUBMIT);
            let mut enc = self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("free_fall.steps"),
                });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("free_fall"),
                    timestamp_writes: None,
                });
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, &self.bind_group, &[]);
                for _ in 0..n {
                    pass.dispatch_workgroups(self.grid.0, self.grid.1, 1);
                }
            }
            self.ctx.queue.submit([enc.finish()]);
            left -= n;
        }
    }

    /// Read positions and velocities back (one copy, one map).
    pub fn read(&self) -> (Vec<Vec4>, Vec<Vec4>) {
        (
            super::read_buffer::<Vec4>(self.ctx, &self.positions, self.count),
            super::read_buffer::<Vec4>(self.ctx, &self.velocities, self.count),
        )
    }
}
