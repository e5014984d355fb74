//! The GPU side: device context, WGSL sources and stage runners.

pub mod batch;
pub mod context;
pub mod dem;
pub mod free_fall;
pub mod law_table;
pub mod shaders;
pub mod stage_timer;

pub use context::{GpuContext, GpuError};

/// Copy `count` elements of `buffer` to the host (blocking). Used only at readbacks,
/// never per step.
pub fn read_buffer<T: bytemuck::Pod>(
    ctx: &GpuContext,
    buffer: &wgpu::Buffer,
    count: usize,
) -> Vec<T> {
    read_buffer_at(ctx, buffer, 0, count)
}

/// Copy elements `first..first + count` of `buffer` to the host (blocking); copies only
/// that range.
pub fn read_buffer_at<T: bytemuck::Pod>(
    ctx: &GpuContext,
    buffer: &wgpu::Buffer,
    first: usize,
    count: usize,
) -> Vec<T> {
    let size = (count * std::mem::size_of::<T>()) as u64;
    if size == 0 {
        return Vec::new();
    }
    let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("readback"),
        });
    let offset = (first * std::mem::size_of::<T>()) as u64;
    enc.copy_buffer_to_buffer(buffer, offset, &staging, 0, size);
    ctx.queue.submit([enc.finish()]);
    let slice = staging.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.device
        .poll(wgpu::PollType::wait_indefinitely())
        .expect("device lost while waiting for a readback");
    rx.recv()
        .expect("map callback dropped")
        .expect("buffer map failed");
    let data = slice.get_mapped_range().expect("mapped range");
    let out = bytemuck::cast_slice::<u8, T>(&data).to_vec();
    drop(data);
    staging.unmap();
    out
}
