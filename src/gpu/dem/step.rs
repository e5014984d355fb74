//! Recording steps: the dispatches of one step, timed or not, and submissions of many.

use super::*;

/// One dispatch of a step: the pipeline, the byte offset of its indirect size written by
/// `dem_tick` (None: direct), and the direct grid.
type Dispatch<'p> = (&'p wgpu::ComputePipeline, Option<u64>, (u32, u32));

impl DemBatch<'_> {
    pub(super) fn dispatch(
        &self,
        pass: &mut wgpu::ComputePass,
        p: &wgpu::ComputePipeline,
        g: (u32, u32),
    ) {
        pass.set_pipeline(p);
        pass.dispatch_workgroups(g.0, g.1, 1);
    }

    /// The neighbour-list stages in dispatch order: (name, pipeline, byte offset of its
    /// indirect size written by `dem_tick`, direct grid).
    pub(super) fn rebuild_stages(&self) -> [RebuildStage<'_>; 3] {
        let p = &self.params;
        let pp = self.pipes;
        [
            ("dem_bin", &pp.bin, 0, (p.sphere_gx, p.sphere_gy)),
            (
                "dem_sort_cells",
                &pp.sort_cells,
                24,
                (p.bucket_gx, p.bucket_gy),
            ),
            ("dem_neighbors", &pp.neighbors, 12, (p.clump_gx, p.clump_gy)),
        ]
    }

    /// The dispatches of one step in order ([`STEP_STAGES`]): (pipeline, byte offset of the
    /// indirect size written by `dem_tick`, or None and the direct grid).
    /// Called once per recorded step, so it builds an array, not a Vec.
    pub(super) fn step_dispatches(&self) -> [Dispatch<'_>; STEP_STAGES.len()] {
        let p = &self.params;
        let pp = self.pipes;
        let [bin, sort, nbr] = self
            .rebuild_stages()
            .map(|(_, pipe, off, g)| (pipe, Some(off), g));
        [
            (&pp.tick, None, (1, 1)),
            bin,
            sort,
            nbr,
            (&pp.forces, None, (p.sphere_gx, p.sphere_gy)),
            (&pp.integrate, None, (p.clump_gx, p.clump_gy)),
        ]
    }

    pub(super) fn record_dispatch(&self, pass: &mut wgpu::ComputePass, d: Dispatch<'_>) {
        match d {
            (pipe, Some(offset), _) => {
                pass.set_pipeline(pipe);
                pass.dispatch_workgroups_indirect(&self.bufs.indirect, offset);
            }
            (pipe, None, g) => self.dispatch(pass, pipe, g),
        }
    }

    /// Record one step; the neighbour-list stages take the indirect sizes of `dem_tick`.
    pub(super) fn record_step(&mut self, pass: &mut wgpu::ComputePass) {
        // Springs are read from table `cur` and written to the other: swap after the step.
        pass.set_bind_group(0, &self.bg0[self.cur], &[]);
        pass.set_bind_group(1, &self.bg1, &[]);
        for d in self.step_dispatches() {
            self.record_dispatch(pass, d);
        }
        self.cur = 1 - self.cur;
    }

    /// Record one step as one timed pass per stage (see [`StageTimer`]).
    pub(super) fn record_timed_step(&mut self, enc: &mut wgpu::CommandEncoder) {
        let Some(timer) = self.timer.as_ref() else {
            return;
        };
        for (k, d) in self.step_dispatches().into_iter().enumerate() {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(STEP_STAGES[k]),
                timestamp_writes: Some(timer.writes(k)),
            });
            pass.set_bind_group(0, &self.bg0[self.cur], &[]);
            pass.set_bind_group(1, &self.bg1, &[]);
            self.record_dispatch(&mut pass, d);
        }
        self.cur = 1 - self.cur;
    }

    /// Run `steps` steps on the GPU without any readback (call [`push`](Self::push) first
    /// when the mirrors changed).
    pub fn run(&mut self, steps: u32) {
        let mut left = steps;
        let mut first = true;
        while left > 0 {
            let n = left.min(STEPS_PER_SUBMIT);
            let mut enc = self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("dem.steps"),
                });
            let sample = self.timer.as_mut().and_then(|t| t.pick(n));
            let before = sample.unwrap_or(n);
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("dem.step"),
                    timestamp_writes: None,
                });
                if first && self.needs_pose {
                    pass.set_bind_group(0, &self.bg0[self.cur], &[]);
                    self.dispatch(
                        &mut pass,
                        &self.pipes.pose,
                        (self.params.clump_gx, self.params.clump_gy),
                    );
                    first = false;
                }
                for _ in 0..before {
                    self.record_step(&mut pass);
                }
            }
            if sample.is_some() {
                self.record_timed_step(&mut enc);
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("dem.step"),
                    timestamp_writes: None,
                });
                for _ in before + 1..n {
                    self.record_step(&mut pass);
                }
                drop(pass);
                if let Some(t) = self.timer.as_mut() {
                    t.resolve(&mut enc);
                }
            }
            self.ctx.queue.submit([enc.finish()]);
            self.needs_pose = false;
            left -= n;
        }
        self.steps += u64::from(steps);
    }
}
