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
