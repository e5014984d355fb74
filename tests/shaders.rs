//! Every WGSL stage parses and validates, and every Pod struct matches its WGSL twin's
//! layout as naga computes it.

use gpudem::gpu::free_fall::FreeFallParams;
use gpudem::gpu::shaders::{STAGES, stage_source};

fn module(stage: &str) -> naga::Module {
    let src = stage_source(stage);
    naga::front::wgsl::parse_str(&src)
        .unwrap_or_else(|e| panic!("{stage}: {}", e.emit_to_string(&src)))
}

#[test]
fn every_stage_parses_and_validates() {
    for (name, _) in STAGES {
        let m = module(name);
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&m)
        .unwrap_or_else(|e| panic!("{name}: {e:?}"));
    }
}

/// (size, [(member, offset)]) of a WGSL struct, from naga's layouter.
fn wgsl_layout(stage: &str, name: &str) -> (u32, Vec<(String, u32)>) {
    let m = module(stage);
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(m.to_ctx()).expect("layout");
    for (h, ty) in m.types.iter() {
        if ty.name.as_deref() == Some(name) {
            if let naga::TypeInner::Struct { members, .. } = &ty.inner {
                let fields = members
                    .iter()
                    .map(|mb| (mb.name.clone().unwrap_or_default(), mb.offset))
                    .collect();
                return (layouter[h].size, fields);
            }
        }
    }
    panic!("struct {name} not found in stage {stage}");
}

#[test]
fn free_fall_params_layout_matches_wgsl_twin() {
    let (size, fields) = wgsl_layout("free_fall", "FreeFallParams");
    assert_eq!(size as usize, std::mem::size_of::<FreeFallParams>());
    let host = [
        ("gravity", std::mem::offset_of!(FreeFallParams, gravity)),
        ("dt", std::mem::offset_of!(FreeFallParams, dt)),
        ("count", std::mem::offset_of!(FreeFallParams, count)),
        ("grid_x", std::mem::offset_of!(FreeFallParams, grid_x)),
        ("_pad0", std::mem::offset_of!(FreeFallParams, _pad)),
    ];
    for (name, off) in host {
        let wgsl = fields
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("{name} missing in WGSL"));
        assert_eq!(wgsl.1 as usize, off, "offset of {name}");
    }
}

fn assert_layout(stage: &str, wgsl_name: &str, size: usize, host: &[(&str, usize)]) {
    let (wsize, fields) = wgsl_layout(stage, wgsl_name);
    assert_eq!(wsize as usize, size, "size of {wgsl_name}");
    for (name, off) in host {
        let wgsl = fields
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("{name} missing in WGSL {wgsl_name}"));
        assert_eq!(wgsl.1 as usize, *off, "offset of {wgsl_name}.{name}");
    }
}

#[test]
fn dem_structs_match_their_wgsl_twins() {
    use gpudem::gpu::dem::{GpuClump, GpuWall, SimParams, WorldParams};
    use std::mem::{offset_of, size_of};
    assert_layout(
        "dem_forces",
        "SimParams",
        size_of::<SimParams>(),
        &[
            ("n_spheres", offset_of!(SimParams, n_spheres)),
            ("n_clumps", offset_of!(SimParams, n_clumps)),
            ("n_worlds", offset_of!(SimParams, n_worlds)),
            ("n_buckets", offset_of!(SimParams, n_buckets)),
            ("sphere_gx", offset_of!(SimParams, sphere_gx)),
            ("sphere_gy", offset_of!(SimParams, sphere_gy)),
            ("clump_gx", offset_of!(SimParams, clump_gx)),
            ("clump_gy", offset_of!(SimParams, clump_gy)),
            ("cell_size", offset_of!(SimParams, cell_size)),
            ("skin", offset_of!(SimParams, skin)),
        ],
    );
    assert_layout(
        "dem_forces",
        "Wall",
        size_of::<GpuWall>(),
        &[("a", 0), ("b", 16), ("c", 32)],
    );
    assert_layout(
        "dem_forces",
        "WorldParams",
        size_of::<WorldParams>(),
        &[
            ("gravity", offset_of!(WorldParams, gravity)),
            ("dt", offset_of!(WorldParams, dt)),
            ("t0", offset_of!(WorldParams, t0)),
            ("enabled", offset_of!(WorldParams, enabled)),
            ("n_walls", offset_of!(WorldParams, n_walls)),
            ("rolling_radius", offset_of!(WorldParams, rolling_radius)),
            (
                "clamp_attractive",
                offset_of!(WorldParams, clamp_attractive),
            ),
            ("table_base", offset_of!(WorldParams, table_base)),
            ("table_mask", offset_of!(WorldParams, table_mask)),
            ("seed_seed", offset_of!(WorldParams, seed_seed)),
            ("seed_seed_r", offset_of!(WorldParams, seed_seed_r)),
            ("seed_wall", offset_of!(WorldParams, seed_wall)),
            ("seed_wall_r", offset_of!(WorldParams, seed_wall_r)),
            ("walls", offset_of!(WorldParams, walls)),
        ],
    );
    assert_layout(
        "dem_integrate",
        "Clump",
        size_of::<GpuClump>(),
        &[
            ("pos", offset_of!(GpuClump, pos)),
            ("q", offset_of!(GpuClump, q)),
            ("w_world", offset_of!(GpuClump, w_world)),
        ],
    );
}

#[test]
fn wgsl_capacity_constants_match_the_host() {
    let src = gpudem::gpu::shaders::stage_source("dem_forces");
    for (name, v) in [
        ("NBR_CAP", gpudem::gpu::dem::NBR_CAP),
        ("SPRING_CAP", gpudem::gpu::dem::SPRING_CAP),
        (
            "ST_SPRING_NEED",
            gpudem::gpu::dem::status::SPRING_NEED as u32,
        ),
        ("ST_WORLDS", gpudem::gpu::dem::status::WORDS as u32),
        ("ST_PER_WORLD", gpudem::gpu::dem::status::PER_WORLD as u32),
        ("WALL_SLOTS", gpudem::gpu::dem::WALL_SLOTS),
        ("MAX_WALLS", gpudem::gpu::dem::MAX_WALLS as u32),
        ("CELL_CAP", gpudem::gpu::dem::CELL_CAP),
        ("ST_CELL_NEED", gpudem::gpu::dem::status::CELL_NEED as u32),
    ] {
        assert!(
            src.contains(&format!("const {name}: u32 = {v}u;")),
            "{name} differs between WGSL and host"
        );
    }
}
