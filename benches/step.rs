//! Registers the library's bench bodies (src/bench.rs) with criterion, sizes swept with
//! `BenchmarkId`. Run: `cargo bench`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use gpudem::bench;
use gpudem::gpu::GpuContext;

const STEPS: u32 = 100;

fn free_fall(c: &mut Criterion) {
    let mut group = c.benchmark_group("free_fall");
    let gpu = GpuContext::new(None).ok();
    for n in [10_000usize, 100_000, 1_000_000] {
        group.throughput(Throughput::Elements((n as u64) * u64::from(STEPS)));
        let mut cpu = bench::free_fall_cpu(n);
        group.bench_with_input(BenchmarkId::new("cpu", n), &n, |b, _| b.iter(|| cpu(STEPS)));
        if let Some(ctx) = &gpu {
            let mut g = bench::free_fall_gpu(ctx, n);
            group.bench_with_input(BenchmarkId::new("gpu", n), &n, |b, _| b.iter(|| g(STEPS)));
        }
    }
    group.finish();
}

/// The DEM step on the dense bed: GPU pipeline (one world) and CPU reference.
fn dem_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("dem_step");
    group.sample_size(10);
    let gpu = GpuContext::new(None).ok();
    let pipes = gpu
        .as_ref()
        .and_then(|ctx| gpudem::gpu::dem::DemPipelines::new(ctx).ok());
    for n in [1_000usize, 20_000, 100_000] {
        group.throughput(Throughput::Elements((n as u64) * 20));
        group.bench_with_input(BenchmarkId::new("cpu", n), &n, |b, &n| {
            b.iter(|| bench::bench_cpu(n, 1, 20, 1))
        });
        if let (Some(ctx), Some(p)) = (&gpu, &pipes) {
            group.bench_with_input(BenchmarkId::new("gpu", n), &n, |b, &n| {
                b.iter(|| bench::bench_gpu(ctx, p, n, 1, 1, 20).expect("fits"))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, free_fall, dem_step);
criterion_main!(benches);
