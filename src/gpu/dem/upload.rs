//! Host to GPU: what the host changed in the mirrors since the last upload.

use super::*;
use crate::config::{RollingModel, RollingRadius, TangentialLimit};

fn world_params(
    w: &World,
    active: bool,
    slot: &Slot,
    mesh_base: u32,
) -> Result<WorldParams, String> {
    let (walls, n_walls) = encode_walls(&w.walls)?;
    let pair = |p: &crate::physics::contact::PairParams| [p.e_star, p.g_star, p.beta, p.mu_s];
    Ok(WorldParams {
        gravity: w.gravity.to_array(),
        dt: w.dt,
        t0: w.time as f32,
        enabled: u32::from(active),
        n_walls,
        rolling_radius: match w.options.rolling_radius {
            RollingRadius::ContactDistance => 0,
            RollingRadius::EffectiveRadius => 1,
        },
        clamp_attractive: u32::from(w.options.clamp_attractive),
        table_base: slot.table_base,
        table_mask: slot.table_mask,
        rolling_torsion: u32::from(w.options.rolling_torsion),
        rolling_model: match w.options.rolling_model {
            RollingModel::ConstantDirectionalTorque => ROLLING_CDT,
            RollingModel::ElasticPlasticSpringDashpot => ROLLING_EPSD,
        },
        tangential_limit: match w.options.tangential_limit {
            TangentialLimit::SpringAndDamping => LIMIT_SPRING_AND_DAMPING,
            TangentialLimit::Spring => LIMIT_SPRING,
        },
        mesh_base,
        n_meshes: w.meshes.len() as u32,
        seed_seed: pair(&w.seed_seed),
        seed_seed_r: [
            w.seed_seed.mu_r,
            w.seed_seed.cohesion,
            w.options.rolling_damping,
            0.0,
        ],
        seed_wall: pair(&w.seed_wall),
        seed_wall_r: [
            w.seed_wall.mu_r,
            w.seed_wall.cohesion,
            w.options.rolling_damping,
            0.0,
        ],
        walls,
    })
}

impl DemBatch<'_> {
    /// Upload what the host changed in the mirrors: new or changed bodies (which request a
    /// neighbour-list rebuild and a placement of the spheres), and every world's
    /// parameters, time and walls (a few hundred bytes per world).
    pub fn push(&mut self) -> Result<(), DemError> {
        let q = &self.ctx.queue;
        let mut wp = Vec::with_capacity(self.worlds.len());
        let mut any_changed = false;
        for (wi, w) in self.worlds.iter().enumerate() {
            let mut changed = false;
            let slot = &mut self.slots[wi];
            if w.bodies.len() > slot.cap.clumps {
                return Err(DemError::Overflow {
                    buffer: "clumps",
                    capacity: slot.cap.clumps as u64,
                    needed: w.bodies.len() as u64,
                    hint: " (world capacity reserved at batch creation)",
                });
            }
            let ns = w.sphere_count();
            if ns > slot.cap.spheres {
                return Err(DemError::Overflow {
                    buffer: "spheres",
                    capacity: slot.cap.spheres as u64,
                    needed: ns as u64,
                    hint: " (world capacity reserved at batch creation)",
                });
            }
            if slot.uploaded > w.bodies.len() {
                // Bodies were removed: re-send everything of this world.
                slot.uploaded = 0;
                slot.uploaded_spheres = 0;
            }
            if slot.uploaded < w.bodies.len() {
                let first = slot.uploaded;
                let mut info = Vec::new();
                let mut local = Vec::new();
                let mut sinfo = Vec::new();
                let s0 = w.bodies[first].first_sphere as usize;
                for (bi, b) in w.bodies.iter().enumerate().skip(first) {
                    let t = &w.templates[b.template as usize];
                    info.push([
                        wi as u32,
                        (slot.sphere_base + b.first_sphere as usize) as u32,
                        t.elements.len() as u32,
                        1,
                    ]);
                    for e in &t.elements {
                        if e.radius > self.max_radius * 1.0001 {
                            return Err(DemError::Limit {
                                what: format!(
                                    "sphere radius of world {wi} body {bi} (um; the batch's grid was sized for the largest radius given)"
                                ),
                                needed: (e.radius * 1e6) as u64,
                                allowed: (self.max_radius * 1e6) as u64,
                            });
                        }
                        local.push([e.offset[0], e.offset[1], e.offset[2], e.radius]);
                        sinfo.push([(slot.clump_base + bi) as u32, wi as u32, 1, 0]);
                    }
                }
                q.write_buffer(
                    &self.bufs.clump_info,
                    ((slot.clump_base + first) * 16) as u64,
                    bytemuck::cast_slice(&info),
                );
                q.write_buffer(
                    &self.bufs.sphere_local,
                    ((slot.sphere_base + s0) * 16) as u64,
                    bytemuck::cast_slice(&local),
                );
                q.write_buffer(
                    &self.bufs.sphere_info,
                    ((slot.sphere_base + s0) * 16) as u64,
                    bytemuck::cast_slice(&sinfo),
                );
                slot.uploaded = w.bodies.len();
                slot.uploaded_spheres = ns;
            }
            let clumps: Vec<GpuClump> = w.bodies.iter().map(gpu_clump).collect();
            // Only the clumps the host changed (or added) since the GPU last had them:
            // from the first one that differs on.
            let synced = &self.synced[wi];
            let first = clumps
                .iter()
                .zip(synced.iter())
                .position(|(a, b)| a != b)
                .unwrap_or(synced.len().min(clumps.len()));
            if first < clumps.len() || clumps.len() != synced.len() {
                changed = true;
            }
            if first < clumps.len() {
                q.write_buffer(
                    &self.bufs.clumps,
                    ((slot.clump_base + first) * std::mem::size_of::<GpuClump>()) as u64,
                    bytemuck::cast_slice(&clumps[first..]),
                );
            }
            self.synced[wi] = clumps;
            if changed {
                // Ask this world for a rebuild. Only the request word is written: one the
                // last step raised on the GPU (skin test) stays raised.
                q.write_buffer(
                    &self.bufs.world_flags,
                    (8 * wi) as u64,
                    bytemuck::bytes_of(&1u32),
                );
            }
            any_changed |= changed;
            wp.push(
                world_params(w, self.active[wi], slot, self.meshes.base[wi])
                    .map_err(|message| DemError::World { world: wi, message })?,
            );
            // A masked world may be a placeholder without its meshes (`run_batch`).
            if self.active[wi] && !w.meshes.is_empty() {
                let h = self
                    .meshes
                    .headers(wi, &w.meshes, w.time, &w.seed_wall)
                    .map_err(|message| DemError::World { world: wi, message })?;
                q.write_buffer(
                    &self.bufs.mesh_data,
                    u64::from(self.meshes.base[wi]) * 4,
                    bytemuck::cast_slice(&h),
                );
            }
        }
        q.write_buffer(&self.bufs.worlds, 0, bytemuck::cast_slice(&wp));
        q.write_buffer(
            &self.bufs.world_steps,
            0,
            bytemuck::cast_slice(&vec![0u32; self.worlds.len()]),
        );
        let st = vec![0u32; status::WORDS + status::PER_WORLD * self.worlds.len()];
        q.write_buffer(&self.bufs.status, 0, bytemuck::cast_slice(&st));
        if any_changed {
            self.needs_pose = true;
        }
        self.size_grids();
        Ok(())
    }

    /// The slots the per-sphere and per-clump stages visit: every body of every active
    /// world (one invocation each), not every slot reserved, so a filling world's unused
    /// capacity and the finished worlds of a batch cost nothing. Uploaded, and the grids
    /// sized, when the set changed.
    fn size_grids(&mut self) {
        let live: Vec<(bool, usize, usize)> = self
            .worlds
            .iter()
            .enumerate()
            .map(|(wi, w)| (self.active[wi], w.bodies.len(), w.sphere_count()))
            .collect();
        if self.live_key == live {
            return;
        }
        let (mut spheres, mut clumps) = (Vec::new(), Vec::new());
        for (wi, w) in self.worlds.iter().enumerate() {
            if self.active[wi] {
                let slot = &self.slots[wi];
                let (s0, c0) = (slot.sphere_base as u32, slot.clump_base as u32);
                spheres.extend(s0..s0 + w.sphere_count() as u32);
                clumps.extend(c0..c0 + w.bodies.len() as u32);
            }
        }
        let q = &self.ctx.queue;
        q.write_buffer(&self.bufs.live_spheres, 0, bytemuck::cast_slice(&spheres));
        q.write_buffer(&self.bufs.live_clumps, 0, bytemuck::cast_slice(&clumps));
        let (sgx, sgy) = super::grid(self.ctx, spheres.len());
        let (cgx, cgy) = super::grid(self.ctx, clumps.len());
        let p = &mut self.params;
        (p.sphere_gx, p.sphere_gy, p.clump_gx, p.clump_gy) = (sgx, sgy, cgx, cgy);
        (p.n_live_spheres, p.n_live_clumps) = (spheres.len() as u32, clumps.len() as u32);
        q.write_buffer(&self.bufs.params, 0, bytemuck::bytes_of(&self.params));
        self.live_key = live;
    }
}
