//! `gpudem meter-geometry`: the seed meter's STL files from its config's `[meter]`.

use super::{CmdError, CmdResult};
use crate::config::Config;
use std::path::Path;

/// Write (or with `check`, compare) the wheel's and the housing's STL files of the meter
/// in `config`, at the paths its `[[geometry.meshes]]` entries name. Both entries must be
/// in mm with no transform: the generator writes them in place.
pub fn meter_geometry_cmd(config: &Path, check: bool) -> CmdResult {
    let cfg = Config::load(config)?;
    let s = cfg.scene();
    let m = crate::scene::meter::meter_of(&cfg).map_err(CmdError::BadInput)?;
    let (wheel, housing) = crate::scene::meter::geometry_files(&cfg).map_err(CmdError::BadInput)?;
    let mut stale = Vec::new();
    for (name, bytes) in [(&m.wheel, wheel), (&m.housing, housing)] {
        let (k, spec) = s
            .geometry
            .meshes
            .iter()
            .enumerate()
            .find(|(_, x)| x.name == *name)
            .ok_or_else(|| CmdError::BadInput(format!("no mesh {name:?}")))?;
        if spec.units != crate::config::MeshUnits::Millimetre
            || spec.scale != 1.0
            || spec.rotate_deg != [0.0; 3]
            || spec.translate != [0.0; 3]
        {
            return Err(CmdError::BadInput(format!(
                "geometry.meshes[{k}] ({name}): the generator writes the meter in place, in mm: give it units = \"mm\" and no scale, rotate_deg or translate"
            )));
        }
        let path = cfg.resolve(&spec.file);
        let triangles = (bytes.len() - 84) / 50;
        if check {
            let same = std::fs::read(&path).is_ok_and(|b| b == bytes);
            if !same {
                stale.push(path.display().to_string());
            }
            continue;
        }
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)
                .map_err(|e| CmdError::BadInput(format!("cannot create {}: {e}", dir.display())))?;
        }
        crate::util::write_atomically(&path, &bytes).map_err(CmdError::Other)?;
        println!("{name}: {triangles} triangles -> {}", path.display());
    }
    if !stale.is_empty() {
        return Err(CmdError::CheckFailed(format!(
            "not what `gpudem meter-geometry {}` writes (regenerate them): {}",
            config.display(),
            stale.join(", ")
        )));
    }
    if check {
        println!(
            "the meter's STL files are the generator's output for {}",
            config.display()
        );
    }
    Ok(())
}
