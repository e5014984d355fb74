//! The storage buffers of a batch (one per binding of `shaders/shared/dem.wgsl`) and the
//! bind groups over them.

use super::*;

/// Group 0 of every `dem_*` stage in binding order: binding i is the WGSL variable named
/// `BINDINGS[i]` in `shaders/shared/dem.wgsl` (checked by `tests/shaders.rs`); the layout
/// (a uniform, then [`STORAGE_BUFFERS`] storage buffers) and both bind groups follow it.
/// `springs_in` / `springs_out` are the two spring tables, swapped between the groups.
pub const BINDINGS: [&str; 24] = [
    "params",
    "worlds",
    "world_steps",
    "status",
    "clumps",
    "clump_info",
    "sphere_local",
    "sphere_info",
    "sphere_state",
    "sphere_load",
    "ref_pos",
    "nbr",
    "nbr_count",
    "springs_in",
    "wall_hist",
    "cell_count",
    "cell_slots",
    "springs_out",
    "world_flags",
    "sphere_cell",
    "sphere_aux",
    "live_spheres",
    "live_clumps",
    "mesh_data",
];

pub(super) struct Buffers {
    pub(super) params: wgpu::Buffer,
    pub(super) worlds: wgpu::Buffer,
    pub(super) world_steps: wgpu::Buffer,
    pub(super) status: wgpu::Buffer,
    pub(super) clumps: wgpu::Buffer,
    pub(super) clump_info: wgpu::Buffer,
    pub(super) sphere_local: wgpu::Buffer,
    pub(super) sphere_info: wgpu::Buffer,
    pub(super) sphere_state: wgpu::Buffer,
    pub(super) sphere_load: wgpu::Buffer,
    pub(super) ref_pos: wgpu::Buffer,
    pub(super) nbr: wgpu::Buffer,
    pub(super) nbr_count: wgpu::Buffer,
    /// The two spring tables; `DemBatch::cur` says which holds the current springs.
    pub(super) springs: [wgpu::Buffer; 2],
    pub(super) wall_hist: wgpu::Buffer,
    pub(super) cell_count: wgpu::Buffer,
    pub(super) cell_slots: wgpu::Buffer,
    pub(super) world_flags: wgpu::Buffer,
    pub(super) sphere_cell: wgpu::Buffer,
    pub(super) sphere_aux: wgpu::Buffer,
    pub(super) live_spheres: wgpu::Buffer,
    pub(super) live_clumps: wgpu::Buffer,
    /// Mesh walls (`gpu::dem::mesh`).
    pub(super) mesh_data: wgpu::Buffer,
    pub(super) indirect: wgpu::Buffer,
}

impl Buffers {
    /// Allocate every buffer for `n_worlds` worlds with `nc` clump, `ns` sphere and `nb`
    /// hash-bucket slots in all, upload `params`, and make the two state bind groups
    /// (`[c]` reads springs from table c) and the indirect one.
    pub(super) fn new(
        ctx: &GpuContext,
        pipes: &DemPipelines,
        params: &SimParams,
        n_worlds: usize,
        nc: usize,
        ns: usize,
        nb: usize,
        mesh_words: usize,
    ) -> Result<(Buffers, [wgpu::BindGroup; 2], wgpu::BindGroup), DemError> {
        let limit = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        let device = &ctx.device;
        let make = |label: &'static str, bytes: usize| -> Result<wgpu::Buffer, DemError> {
            let size = (bytes.max(16) as u64).next_multiple_of(16);
            if size > limit {
                return Err(DemError::Limit {
                    what: format!("storage buffer {label} (bytes)"),
                    needed: size,
                    allowed: limit,
                });
            }
            Ok(device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_DST
                    | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }))
        };
        let cap = NBR_CAP as usize;
        // Tangential springs, and rolling springs (EPSD) after them where some world uses EPSD.
        let halves = if params.roll_springs > 0 { 2 } else { 1 };
        let bufs = Buffers {
            params: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("params"),
                size: std::mem::size_of::<SimParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            worlds: make("worlds", n_worlds * std::mem::size_of::<WorldParams>())?,
            world_steps: make("world_steps", n_worlds * 4)?,
            status: make("status", (status::WORDS + status::PER_WORLD * n_worlds) * 4)?,
            clumps: make("clumps", nc * std::mem::size_of::<GpuClump>())?,
            clump_info: make("clump_info", nc * 16)?,
            sphere_local: make("sphere_local", ns * 16)?,
            sphere_info: make("sphere_info", ns * 16)?,
            sphere_state: make("sphere_state", ns * 32)?,
            sphere_load: make("sphere_load", ns * 32)?,
            ref_pos: make("ref_pos", ns * 16)?,
            nbr: make("nbr", ns * cap * 4)?,
            nbr_count: make("nbr_count", ns * 4)?,
            springs: [
                make("springs", ns * SPRING_CAP as usize * 16 * halves)?,
                make("springs", ns * SPRING_CAP as usize * 16 * halves)?,
            ],
            wall_hist: make("wall_hist", ns * WALL_SLOTS as usize * 12 * halves)?,
            cell_count: make("cell_count", nb * 4)?,
            cell_slots: make("cell_slots", nb * CELL_CAP as usize * 4)?,
            world_flags: make("world_flags", n_worlds * 8)?,
            sphere_cell: make("sphere_cell", ns * 4)?,
            sphere_aux: make("sphere_aux", ns * 16)?,
            live_spheres: make("live_spheres", ns * 4)?,
            live_clumps: make("live_clumps", nc * 4)?,
            mesh_data: make("mesh_data", mesh_words * 4)?,
            indirect: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("indirect"),
                size: 48,
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::INDIRECT
                    | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
        };
        ctx.queue
            .write_buffer(&bufs.params, 0, bytemuck::bytes_of(params));
        let b = &bufs;
        let state_group = |c: usize| {
            let order: Vec<&wgpu::Buffer> = BINDINGS.iter().map(|n| b.binding(n, c)).collect();
            let entries: Vec<wgpu::BindGroupEntry> = order
                .iter()
                .enumerate()
                .map(|(i, buf)| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: buf.as_entire_binding(),
                })
                .collect();
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("dem.state"),
                layout: &pipes.layout0,
                entries: &entries,
            })
        };
        let bg0 = [state_group(0), state_group(1)];
        let bg1 = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("dem.indirect"),
            layout: &pipes.layout1,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: bufs.indirect.as_entire_binding(),
            }],
        });
        Ok((bufs, bg0, bg1))
    }
}

impl Buffers {
    /// The buffer bound as `name` in the state group that reads springs from table `c`.
    fn binding(&self, name: &str, c: usize) -> &wgpu::Buffer {
        match name {
            "params" => &self.params,
            "worlds" => &self.worlds,
            "world_steps" => &self.world_steps,
            "status" => &self.status,
            "clumps" => &self.clumps,
            "clump_info" => &self.clump_info,
            "sphere_local" => &self.sphere_local,
            "sphere_info" => &self.sphere_info,
            "sphere_state" => &self.sphere_state,
            "sphere_load" => &self.sphere_load,
            "ref_pos" => &self.ref_pos,
            "nbr" => &self.nbr,
            "nbr_count" => &self.nbr_count,
            "springs_in" => &self.springs[c],
            "wall_hist" => &self.wall_hist,
            "cell_count" => &self.cell_count,
            "cell_slots" => &self.cell_slots,
            "springs_out" => &self.springs[1 - c],
            "world_flags" => &self.world_flags,
            "sphere_cell" => &self.sphere_cell,
            "sphere_aux" => &self.sphere_aux,
            "live_spheres" => &self.live_spheres,
            "live_clumps" => &self.live_clumps,
            "mesh_data" => &self.mesh_data,
            _ => unreachable!("{name} is not in BINDINGS"),
        }
    }
}
