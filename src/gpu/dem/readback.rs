//! GPU to host: status words into errors, clump states into the mirrors, loads and
//! springs for the parity checks.

use super::*;
use crate::physics::contact::ContactHistory;
use bytemuck::Pod;
use glam::Quat;

impl DemBatch<'_> {
    /// Read the status words (global ones, then two per world).
    pub fn read_status(&self) -> Vec<u32> {
        crate::gpu::read_buffer::<u32>(
            self.ctx,
            &self.bufs.status,
            status::WORDS + status::PER_WORLD * self.worlds.len(),
        )
    }

    /// Read the GPU state into the mirrors (bodies, time, steps) after `steps` steps and
    /// turn the status words into errors.
    pub fn pull(&mut self, steps: u32) -> Result<(), DemError> {
        let st = self.read_status();
        self.rebuilds += u64::from(st[status::REBUILDS]);
        let clumps = crate::gpu::read_buffer::<GpuClump>(
            self.ctx,
            &self.bufs.clumps,
            self.params.n_clumps as usize,
        );
        for (wi, w) in self.worlds.iter_mut().enumerate() {
            if !self.active[wi] {
                continue;
            }
            let base = self.slots[wi].clump_base;
            for (k, b) in w.bodies.iter_mut().enumerate() {
                let c = &clumps[base + k];
                b.pos = Vec3::new(c.pos[0], c.pos[1], c.pos[2]);
                b.vel = Vec3::new(c.vel[0], c.vel[1], c.vel[2]);
                b.q = Quat::from_array(c.q);
                b.w_body = Vec3::new(c.w_body[0], c.w_body[1], c.w_body[2]);
            }
            self.synced[wi] = w.bodies.iter().map(gpu_clump).collect();
            for _ in 0..steps {
                w.time += f64::from(w.dt);
            }
            w.steps += u64::from(steps);
        }
        if st[status::CELL_NEED] != 0 {
            return Err(DemError::Overflow {
                buffer: "cell_slots",
                capacity: u64::from(CELL_CAP),
                needed: u64::from(st[status::CELL_NEED]),
                hint: " (spheres per hash bucket; CELL_CAP must grow for this packing)",
            });
        }
        if st[status::MESH_CLAIMS] != 0 {
            return Err(DemError::Overflow {
                buffer: "mesh claims",
                capacity: u64::from(MESH_CLAIMS),
                needed: u64::from(st[status::MESH_CLAIMS]),
                hint: " (new mesh contacts of one sphere carrying on a spring in one step; MESH_CLAIMS must grow)",
            });
        }
        if st[status::WALL_SLOT] != 0 {
            return Err(DemError::Overflow {
                buffer: "wall_hist",
                capacity: u64::from(WALL_SLOTS),
                needed: u64::from(st[status::WALL_SLOT]),
                hint: " (slots per sphere; fewer walls or box faces per world)",
            });
        }
        // Per-world failures: the first world with one is reported (and should be
        // masked by the caller); every other one is reported at the next pull, since
        // its flag is set again by its next step or rebuild only if the cause persists,
        // so report all of them through `failed_worlds` too.
        self.failed.clear();
        for wi in 0..self.worlds.len() {
            let need = st[status::WORDS + status::PER_WORLD * wi];
            let bad = st[status::WORDS + status::PER_WORLD * wi + 1];
            let springs = st[status::WORDS + status::PER_WORLD * wi + 2];
            if springs != 0 {
                self.failed.push((
                    wi,
                    SimError::Engine(format!(
                        "buffer springs overflowed: capacity {SPRING_CAP} loaded tangential springs per sphere, needed at least {springs} (SPRING_CAP must grow for this scene)"
                    )),
                ));
            } else if need != 0 {
                self.failed.push((
                    wi,
                    SimError::Engine(format!(
                        "buffer nbr overflowed: capacity {NBR_CAP} partners per sphere, needed at least {need} (spheres of other clumps within r_i + r_j + skin; NBR_CAP must grow for this shape)"
                    )),
                ));
            } else if bad != 0 {
                let w = &self.worlds[wi];
                let what = if bad == 1 {
                    "has a non-finite state (NaN or inf)".to_string()
                } else {
                    format!("moves faster than {} m/s", crate::state::MAX_SPEED)
                };
                let c = st[status::BAD_CLUMP] as usize;
                let slot = self.slots[wi];
                let body = if c > slot.clump_base && c <= slot.clump_base + slot.cap.clumps {
                    c - 1 - slot.clump_base
                } else {
                    0
                };
                self.failed.push((
                    wi,
                    SimError::Unstable {
                        step: w.steps,
                        time: w.time,
                        body,
                        what: format!("{what} (within the last {steps} steps)"),
                        cause: w.unstable_cause(),
                    },
                ));
            }
        }
        if let Some((wi, e)) = self.failed.first() {
            return Err(DemError::Unstable {
                world: *wi,
                source: e.clone(),
            });
        }
        Ok(())
    }

    /// Per-body loads of the last step of world `wi` (sums of the sphere loads in sphere
    /// order, as `dem_integrate` does, plus gravity).
    pub fn read_loads(&self, wi: usize) -> Loads {
        let slot = self.slots[wi];
        let w = &self.worlds[wi];
        let ns = w.sphere_count();
        let raw = self.read_range::<[f32; 4]>(&self.bufs.sphere_load, slot.sphere_base * 2, ns * 2);
        let aux = self.read_range::<[u32; 4]>(&self.bufs.sphere_aux, slot.sphere_base, ns);
        let mut out = Loads::default();
        let mut pair_sides = 0usize;
        for b in &w.bodies {
            let n = w.templates[b.template as usize].elements.len();
            let (mut f, mut t) = (Vec3::ZERO, Vec3::ZERO);
            for s in b.first_sphere as usize..b.first_sphere as usize + n {
                f += Vec3::from_slice(&raw[2 * s][..3]);
                t += Vec3::from_slice(&raw[2 * s + 1][..3]);
                let bits = aux[s][3];
                pair_sides += (bits & 0xffff) as usize; // each pair counted by both spheres
                out.contacts += (bits >> 16) as usize; // walls
            }
            out.forces.push(f + w.gravity * b.mass);
            out.torques.push(t);
        }
        out.contacts += pair_sides / 2;
        out
    }

    /// The partner of a spring-table entry (its w word) as the CPU reference keys it: a
    /// world-local sphere id, or `MESH_KEY` + triangle (the world's numbering) for a
    /// mesh spring.
    pub(super) fn spring_partner(&self, wi: usize, w: f32) -> u32 {
        let id = w as u32;
        if id >= self.params.n_spheres {
            crate::state::MESH_KEY + (id - self.params.n_spheres)
        } else {
            id - self.slots[wi].sphere_base as u32
        }
    }

    /// Contact history of world `wi` keyed like the CPU reference's (`World::history`):
    /// (sphere a, sphere b), a < b, world-local sphere ids; walls as
    /// (sphere, WALL_KEY + wall * 8 + face); meshes as (sphere, MESH_KEY + triangle).
    /// Only non-zero entries. Pairs are read from
    /// sphere a's spring table (sphere b holds the same spring).
    pub fn read_history(&self, wi: usize) -> Vec<((u32, u32), ContactHistory)> {
        let slot = self.slots[wi];
        let w = &self.worlds[wi];
        let ns = w.sphere_count();
        let cap = SPRING_CAP as usize;
        let (sp, roll) = self.read_spring_table(self.cur, wi);
        let aux = self.read_range::<[u32; 4]>(&self.bufs.sphere_aux, slot.sphere_base, ns);
        let ws = WALL_SLOTS as usize;
        let (wh, wr) = self.read_wall_table(wi);
        let mut out = Vec::new();
        for i in 0..ns {
            let n = (aux[i][0] as usize).min(cap);
            for (e, r) in sp[i * cap..i * cap + n]
                .iter()
                .zip(&roll[i * cap..i * cap + n])
            {
                let v = ContactHistory {
                    tangential: Vec3::new(e[0], e[1], e[2]),
                    rolling: Vec3::new(r[0], r[1], r[2]),
                };
                let key = self.spring_partner(wi, e[3]);
                if v.is_zero() {
                    continue;
                }
                if key >= crate::state::MESH_KEY || (i as u32) < key {
                    out.push(((i as u32, key), v));
                }
            }
            let mut s0 = 0;
            for (wk, wall) in w.walls.iter().enumerate() {
                let faces = wall.faces();
                for f in 0..faces {
                    let k = (i * ws + s0 + f) * 3;
                    let v = ContactHistory {
                        tangential: Vec3::from_slice(&wh[k..k + 3]),
                        rolling: Vec3::from_slice(&wr[k..k + 3]),
                    };
                    let loaded = (aux[i][2] >> (s0 + f)) & 1 == 1;
                    if loaded && !v.is_zero() {
                        out.push((
                            (i as u32, crate::state::WALL_KEY + wk as u32 * 8 + f as u32),
                            v,
                        ));
                    }
                }
                s0 += faces;
            }
        }
        out.sort_by_key(|e| e.0);
        out
    }

    /// World `wi`'s part of spring table `table`: the tangential entries (partner id in
    /// w) and the rolling ones at the same index (zero where no world uses EPSD).
    pub(super) fn read_spring_table(
        &self,
        table: usize,
        wi: usize,
    ) -> (Vec<[f32; 4]>, Vec<[f32; 4]>) {
        let slot = self.slots[wi];
        let cap = SPRING_CAP as usize;
        let n = self.worlds[wi].sphere_count() * cap;
        let first = slot.sphere_base * cap;
        let buf = &self.bufs.springs[table];
        let sp = self.read_range::<[f32; 4]>(buf, first, n);
        let roll = if self.params.roll_springs > 0 {
            self.read_range::<[f32; 4]>(buf, self.params.roll_springs as usize + first, n)
        } else {
            vec![[0.0; 4]; n]
        };
        (sp, roll)
    }

    /// World `wi`'s part of the wall history: tangential and rolling (zero where no world
    /// uses EPSD), 3 floats per slot.
    pub(super) fn read_wall_table(&self, wi: usize) -> (Vec<f32>, Vec<f32>) {
        let slot = self.slots[wi];
        let ws = WALL_SLOTS as usize;
        let n = self.worlds[wi].sphere_count() * ws * 3;
        let first = slot.sphere_base * ws * 3;
        let wh = self.read_range::<f32>(&self.bufs.wall_hist, first, n);
        let wr = if self.params.roll_springs > 0 {
            self.read_range::<f32>(
                &self.bufs.wall_hist,
                self.params.roll_walls as usize + first,
                n,
            )
        } else {
            vec![0.0; n]
        };
        (wh, wr)
    }

    pub(super) fn read_range<T: Pod>(
        &self,
        buf: &wgpu::Buffer,
        first: usize,
        count: usize,
    ) -> Vec<T> {
        crate::gpu::read_buffer_at::<T>(self.ctx, buf, first, count)
    }
}
