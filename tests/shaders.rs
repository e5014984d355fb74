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
            ("bucket_gx", offset_of!(SimParams, bucket_gx)),
            ("bucket_gy", offset_of!(SimParams, bucket_gy)),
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
            ("rolling_torsion", offset_of!(WorldParams, rolling_torsion)),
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

/// (WGSL member, Rust offset, Rust size) of every field of a Pod struct, padding included.
macro_rules! fields {
    ($t:ty; $($w:literal => $f:ident),* $(,)?) => {{
        let z: $t = bytemuck::Zeroable::zeroed();
        vec![$(($w, std::mem::offset_of!($t, $f), std::mem::size_of_val(&z.$f))),*]
    }};
}

/// Every member of the WGSL struct and every field of its Rust twin agree: the same size,
/// every Rust field listed (their sizes add up to the struct's), every listed field at the
/// same offset in WGSL, and every WGSL member either listed or a padding member (`_...`)
/// inside a listed Rust padding field.
fn assert_every_field(stage: &str, wgsl_name: &str, size: usize, host: &[(&str, usize, usize)]) {
    let (wsize, members) = wgsl_layout(stage, wgsl_name);
    assert_eq!(wsize as usize, size, "size of {wgsl_name}");
    let covered: usize = host.iter().map(|h| h.2).sum();
    assert_eq!(
        covered, size,
        "{wgsl_name}: the listed Rust fields do not cover the struct"
    );
    for (name, off, _) in host {
        let m = members
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("{wgsl_name}.{name} missing in WGSL"));
        assert_eq!(m.1 as usize, *off, "offset of {wgsl_name}.{name}");
    }
    for (name, off) in &members {
        if host.iter().any(|h| h.0 == name) {
            continue;
        }
        let off = *off as usize;
        assert!(
            name.starts_with('_')
                && host
                    .iter()
                    .any(|(h, o, s)| h.starts_with('_') && off >= *o && off < o + s),
            "WGSL {wgsl_name}.{name} (offset {off}) has no Rust twin"
        );
    }
}

#[test]
fn every_field_of_every_shared_struct_matches_its_wgsl_twin() {
    use gpudem::gpu::dem::{GpuClump, GpuWall, SimParams, WorldParams};
    use std::mem::size_of;
    assert_every_field(
        "dem_forces",
        "SimParams",
        size_of::<SimParams>(),
        &fields!(SimParams;
            "n_spheres" => n_spheres, "n_clumps" => n_clumps, "n_worlds" => n_worlds,
            "n_buckets" => n_buckets, "n_live_spheres" => n_live_spheres, "sphere_gx" => sphere_gx,
            "sphere_gy" => sphere_gy, "clump_gx" => clump_gx, "clump_gy" => clump_gy,
            "bucket_gx" => bucket_gx, "bucket_gy" => bucket_gy, "n_live_clumps" => n_live_clumps,
            "cell_size" => cell_size, "skin" => skin, "roll_springs" => roll_springs,
            "roll_walls" => roll_walls),
    );
    assert_every_field(
        "dem_forces",
        "Wall",
        size_of::<GpuWall>(),
        &fields!(GpuWall; "a" => a, "b" => b, "c" => c),
    );
    assert_every_field(
        "dem_forces",
        "WorldParams",
        size_of::<WorldParams>(),
        &fields!(WorldParams;
            "gravity" => gravity, "dt" => dt, "t0" => t0, "enabled" => enabled,
            "n_walls" => n_walls, "rolling_radius" => rolling_radius,
            "clamp_attractive" => clamp_attractive, "table_base" => table_base,
            "table_mask" => table_mask, "rolling_torsion" => rolling_torsion,
            "rolling_model" => rolling_model,
            "tangential_limit" => tangential_limit, "mesh_base" => mesh_base,
            "n_meshes" => n_meshes, "seed_seed" => seed_seed,
            "seed_seed_r" => seed_seed_r, "seed_wall" => seed_wall,
            "seed_wall_r" => seed_wall_r, "walls" => walls),
    );
    assert_every_field(
        "dem_integrate",
        "Clump",
        size_of::<GpuClump>(),
        &fields!(GpuClump;
            "pos" => pos, "vel" => vel, "q" => q, "w_body" => w_body,
            "inertia" => inertia, "w_world" => w_world),
    );
    assert_every_field(
        "free_fall",
        "FreeFallParams",
        size_of::<FreeFallParams>(),
        &fields!(FreeFallParams;
            "gravity" => gravity, "dt" => dt, "count" => count, "grid_x" => grid_x,
            "_pad0" => _pad),
    );
    assert_every_field(
        "law_table",
        "LawTableParams",
        size_of::<gpudem::gpu::law_table::LawTableParams>(),
        &fields!(gpudem::gpu::law_table::LawTableParams;
            "count" => count, "grid_x" => grid_x, "_pad0" => _pad),
    );
}

/// Every `const` of the shared WGSL has its host value checked here, so a constant added
/// on one side only fails this test.
#[test]
fn every_shared_wgsl_constant_equals_its_host_twin() {
    use gpudem::gpu::dem::{self, status};
    let host: Vec<(&str, String)> = vec![
        ("NBR_CAP", format!("{}u", dem::NBR_CAP)),
        ("SPRING_CAP", format!("{}u", dem::SPRING_CAP)),
        ("WALL_SLOTS", format!("{}u", dem::WALL_SLOTS)),
        ("MAX_WALLS", format!("{}u", dem::MAX_WALLS)),
        ("CELL_CAP", format!("{}u", dem::CELL_CAP)),
        ("NO_SLOT", format!("{:#x}u", dem::NO_SLOT)),
        ("MAX_SPEED", format!("{:?}", gpudem::state::MAX_SPEED)),
        ("ST_CELL_NEED", format!("{}u", status::CELL_NEED)),
        ("ST_NBR_NEED", format!("{}u", status::NBR_NEED)),
        ("ST_BAD_CLUMP", format!("{}u", status::BAD_CLUMP)),
        ("ST_REBUILDS", format!("{}u", status::REBUILDS)),
        ("ST_BAD_KIND", format!("{}u", status::BAD_KIND)),
        ("ST_WALL_SLOT", format!("{}u", status::WALL_SLOT)),
        ("ST_SPRING_NEED", format!("{}u", status::SPRING_NEED)),
        ("ST_MESH_CLAIMS", format!("{}u", status::MESH_CLAIMS)),
        ("ST_WORLDS", format!("{}u", status::WORDS)),
        ("ST_PER_WORLD", format!("{}u", status::PER_WORLD)),
        ("ROLLING_CDT", format!("{}u", dem::ROLLING_CDT)),
        ("ROLLING_EPSD", format!("{}u", dem::ROLLING_EPSD)),
        (
            "LIMIT_SPRING_AND_DAMPING",
            format!("{}u", dem::LIMIT_SPRING_AND_DAMPING),
        ),
        ("LIMIT_SPRING", format!("{}u", dem::LIMIT_SPRING)),
        ("MESH_HEADER", format!("{}u", dem::MESH_HEADER_WORDS)),
        ("TRI_WORDS", format!("{}u", dem::TRI_WORDS)),
        ("MESH_FIXED", format!("{}u", dem::MESH_FIXED)),
        ("MESH_TRANSLATE", format!("{}u", dem::MESH_TRANSLATE)),
        ("MESH_ROTATE", format!("{}u", dem::MESH_ROTATE)),
        ("MESH_CLAIMS", format!("{}u", dem::MESH_CLAIMS)),
        ("FEAT_FACE", format!("{}u", dem::FEAT_FACE)),
        ("FEAT_EDGE", format!("{}u", dem::FEAT_EDGE)),
        ("FEAT_VERTEX", format!("{}u", dem::FEAT_VERTEX)),
        (
            "WORKGROUP_SIZE",
            format!("{}u", gpudem::gpu::context::WORKGROUP_SIZE),
        ),
    ];
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/shared");
    let mut seen = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let src = std::fs::read_to_string(&path).unwrap();
        for line in src.lines() {
            let Some(rest) = line.trim().strip_prefix("const ") else {
                continue;
            };
            let (name, rest) = rest.split_once(':').expect("const NAME: type = value;");
            let value = rest
                .split_once('=')
                .expect("a value")
                .1
                .split(';')
                .next()
                .unwrap()
                .trim();
            let name = name.trim();
            let want = host.iter().find(|(n, _)| *n == name).unwrap_or_else(|| {
                panic!(
                    "{}: const {name} has no host twin in this test",
                    path.display()
                )
            });
            assert_eq!(value, want.1, "{name}: WGSL {value}, host {}", want.1);
            seen += 1;
        }
    }
    assert_eq!(
        seen,
        host.len(),
        "every host constant is declared once in the shared WGSL"
    );
}

/// Group 0's bindings in the WGSL (every `dem_*` stage includes the same declarations) are
/// the host's named table `BINDINGS`, in order: binding i is the variable `BINDINGS[i]`,
/// the first a uniform and the rest `STORAGE_BUFFERS` storage buffers.
#[test]
fn wgsl_bindings_are_the_host_binding_table() {
    use gpudem::gpu::dem::{BINDINGS, STORAGE_BUFFERS};
    for stage in gpudem::gpu::dem::STEP_STAGES {
        let m = module(stage);
        let mut found: Vec<(u32, String, bool)> = m
            .global_variables
            .iter()
            .filter_map(|(_, v)| {
                let b = v.binding.as_ref()?;
                (b.group == 0).then(|| {
                    (
                        b.binding,
                        v.name.clone().unwrap_or_default(),
                        v.space == naga::AddressSpace::Uniform,
                    )
                })
            })
            .collect();
        found.sort();
        let names: Vec<&str> = found.iter().map(|(_, n, _)| n.as_str()).collect();
        assert_eq!(names, BINDINGS, "{stage}: group 0 names in binding order");
        for (k, (b, n, uniform)) in found.iter().enumerate() {
            assert_eq!(*b as usize, k, "{stage}: {n} is binding {b}, expected {k}");
            assert_eq!(
                *uniform,
                k == 0,
                "{stage}: {n}: only binding 0 is a uniform"
            );
        }
        assert_eq!(found.len(), 1 + STORAGE_BUFFERS as usize, "{stage}");
    }
}
