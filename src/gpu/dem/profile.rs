//! Where the time of a step goes: timestamp queries of sampled real steps
//! ([`StageTimer`]) and the stage-alone timing of the dense-bed bench.

use super::*;

impl DemBatch<'_> {
    /// Time the stages of one sampled step per submission from now on (timestamp
    /// queries); false when the device has none. See [`StageTimer`].
    pub fn time_stages(&mut self) -> bool {
        if self.timer.is_none() {
            self.timer = StageTimer::new(self.ctx, &STEP_STAGES);
        }
        self.timer.is_some()
    }

    /// Mean GPU time per step of each stage over the sampled steps, ms (empty unless
    /// [`time_stages`](Self::time_stages) was called and a step was sampled), and the
    /// number of steps sampled.
    pub fn stage_times(&self) -> (Vec<(String, f64)>, u64) {
        self.timer
            .as_ref()
            .map(|t| (t.mean_ms(), t.samples()))
            .unwrap_or_default()
    }

    /// Mean wall time of each step stage, ms per dispatch: `reps` repetitions recorded in
    /// one submission and timed with the GPU drained before and after. With every world
    /// marked as rebuilding, `dem_bin` + `dem_forces`, then with `dem_sort_cells`, then with
    /// `dem_neighbors` too are timed (each repetition a consistent rebuild: `dem_forces`
    /// empties the buckets again), and the rebuild stages are the differences from `dem_forces`
    /// timed with no world rebuilding; `dem_tick` and `dem_integrate` alone. The figure
    /// includes the per-dispatch cost (~60 us on lavapipe); the adapter's timestamp queries
    /// are not used, so it is the same kind on every adapter. Advances the state (use on
    /// benchmark worlds only).
    pub fn profile_stages(&mut self, reps: u32) -> Vec<(String, f64)> {
        let p = self.params;
        let pp = self.pipes;
        let time = |seq: &[(&wgpu::ComputePipeline, (u32, u32))], with_tick: bool| -> f64 {
            self.finish();
            let t0 = std::time::Instant::now();
            let mut enc = self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("profile"),
                });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("profile"),
                    timestamp_writes: None,
                });
                pass.set_bind_group(0, &self.bg0[self.cur], &[]);
                pass.set_bind_group(1, &self.bg1, &[]);
                for _ in 0..reps {
                    if with_tick {
                        self.dispatch(&mut pass, &pp.tick, (1, 1));
                    }
                    for (pipe, g) in seq {
                        self.dispatch(&mut pass, pipe, *g);
                    }
                }
            }
            self.ctx.queue.submit([enc.finish()]);
            self.finish();
            t0.elapsed().as_secs_f64() * 1000.0 / f64::from(reps.max(1))
        };
        let sg = (p.sphere_gx, p.sphere_gy);
        self.set_all_rebuilding(false);
        let forces = time(&[(&pp.forces, sg)], false);
        let tick = time(&[], true);
        self.set_all_rebuilding(true);
        let bg = (p.bucket_gx, p.bucket_gy);
        let bin_forces = time(&[(&pp.bin, sg), (&pp.forces, sg)], false);
        let sorted = time(
            &[(&pp.bin, sg), (&pp.sort_cells, bg), (&pp.forces, sg)],
            false,
        );
        let all = time(
            &[
                (&pp.bin, sg),
                (&pp.sort_cells, bg),
                (&pp.neighbors, (p.clump_gx, p.clump_gy)),
                (&pp.forces, sg),
            ],
            false,
        );
        self.set_all_rebuilding(false);
        let integrate = time(&[(&pp.integrate, (p.clump_gx, p.clump_gy))], false);
        vec![
            ("dem_tick".into(), tick),
            ("dem_bin".into(), (bin_forces - forces).max(0.0)),
            ("dem_sort_cells".into(), (sorted - bin_forces).max(0.0)),
            ("dem_neighbors".into(), (all - sorted).max(0.0)),
            ("dem_forces".into(), forces),
            ("dem_integrate".into(), integrate),
        ]
    }
}
