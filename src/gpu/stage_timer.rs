//! Where a real step's GPU time goes, stage by stage: timestamp queries around each
//! dispatch of one sampled step per submission.
//!
//! The sampled step is recorded as one compute pass per stage, each with a timestamp at
//! its beginning and end (`wgpu::Features::TIMESTAMP_QUERY`, which lavapipe has); every
//! other step of the submission is recorded as usual, all stages in one pass. The step
//! sampled moves through the submission (index `(7 k + 3) mod n` in the k-th one), so
//! the rebuild steps are sampled at their own rate, and a stage's mean over the samples
//! is its GPU time per step of the run. A rebuild stage on a step that does not rebuild
//! is an empty indirect dispatch: what it costs then is in its mean too.
//! The figure includes the stage's pass boundary (on lavapipe the per-dispatch cost of
//! ~40-60 us); the timer changes no state, so the run it measures is the run without it.

/// Timestamp queries and their running sums for the stages of one step.
pub struct StageTimer {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    /// Nanoseconds per timestamp tick.
    period_ns: f64,
    names: Vec<&'static str>,
    /// Summed GPU time per stage over the samples, ms.
    sums_ms: Vec<f64>,
    samples: u64,
    submissions: u64,
    /// A sampled step was submitted and not read yet.
    pending: bool,
}

impl StageTimer {
    /// A timer for `names` (the stages of a step, in dispatch order), or None when the
    /// device was created without timestamp queries.
    pub fn new(ctx: &super::GpuContext, names: &[&'static str]) -> Option<StageTimer> {
        if !ctx.features.contains(wgpu::Features::TIMESTAMP_QUERY) {
            return None;
        }
        let count = 2 * names.len() as u32;
        let queries = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("dem.stage_timer"),
            ty: wgpu::QueryType::Timestamp,
            count,
        });
        let resolve = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("dem.stage_timer.resolve"),
            size: u64::from(count) * 8,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        Some(StageTimer {
            queries,
            resolve,
            period_ns: f64::from(ctx.queue.get_timestamp_period()),
            names: names.to_vec(),
            sums_ms: vec![0.0; names.len()],
            samples: 0,
            submissions: 0,
            pending: false,
        })
    }

    /// Which step of a submission of `n` steps to sample (None: this submission is not
    /// sampled, because the last sample was not read yet).
    pub fn pick(&mut self, n: u32) -> Option<u32> {
        if self.pending || n == 0 {
            return None;
        }
        let k = self.submissions;
        self.submissions += 1;
        Some(((7 * k + 3) % u64::from(n)) as u32)
    }

    /// The timestamp writes around stage `stage` of the sampled step.
    pub fn writes(&self, stage: usize) -> wgpu::ComputePassTimestampWrites<'_> {
        wgpu::ComputePassTimestampWrites {
            query_set: &self.queries,
            beginning_of_pass_write_index: Some(2 * stage as u32),
            end_of_pass_write_index: Some(2 * stage as u32 + 1),
        }
    }

    /// Record the resolve of the sampled step's timestamps (after its passes).
    pub fn resolve(&mut self, enc: &mut wgpu::CommandEncoder) {
        enc.resolve_query_set(
            &self.queries,
            0..2 * self.names.len() as u32,
            &self.resolve,
            0,
        );
        self.pending = true;
    }

    /// Read the sampled step's timestamps (the GPU must have finished it) into the sums.
    pub fn collect(&mut self, ctx: &super::GpuContext) {
        if !self.pending {
            return;
        }
        self.pending = false;
        let ticks = super::read_buffer::<u64>(ctx, &self.resolve, 2 * self.names.len());
        for (k, sum) in self.sums_ms.iter_mut().enumerate() {
            let (t0, t1) = (ticks[2 * k], ticks[2 * k + 1]);
            *sum += t1.saturating_sub(t0) as f64 * self.period_ns * 1e-6;
        }
        self.samples += 1;
    }

    /// Mean GPU time per step of each stage, ms, in dispatch order; empty before a sample.
    pub fn mean_ms(&self) -> Vec<(String, f64)> {
        if self.samples == 0 {
            return Vec::new();
        }
        self.names
            .iter()
            .zip(&self.sums_ms)
            .map(|(n, s)| (n.to_string(), s / self.samples as f64))
            .collect()
    }

    /// Steps sampled so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }
}
