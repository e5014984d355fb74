//! A loaded config ([`Config`]): a scene that passed every rule, with where it came from
//! and the files it names; its model parameters by path, and its canonical form and hash.

use super::*;

/// The model parameters a calibration factor may set.
pub const CALIBRATABLE_PARAMETERS: [&str; 10] = [
    "materials.seed.poisson_ratio",
    "materials.seed.shear_modulus",
    "interactions.seed_seed.restitution",
    "interactions.seed_seed.static_friction",
    "interactions.seed_seed.rolling_friction",
    "interactions.seed_aluminium.restitution",
    "interactions.seed_aluminium.static_friction",
    "interactions.seed_aluminium.rolling_friction",
    "materials.aluminium.poisson_ratio",
    "materials.aluminium.shear_modulus",
];

/// The model parameter at `path` (a [`CALIBRATABLE_PARAMETERS`] path, a wall material's
/// or a mesh's), None when `path` names none.
pub(super) fn parameter_mut<'a>(s: &'a mut SceneFile, path: &str) -> Option<&'a mut f64> {
    Some(match path {
        "materials.seed.poisson_ratio" => &mut s.materials.seed.poisson_ratio,
        "materials.seed.shear_modulus" => &mut s.materials.seed.shear_modulus,
        "materials.aluminium.poisson_ratio" => &mut s.materials.aluminium.poisson_ratio,
        "materials.aluminium.shear_modulus" => &mut s.materials.aluminium.shear_modulus,
        "interactions.seed_seed.restitution" => &mut s.interactions.seed_seed.restitution,
        "interactions.seed_seed.static_friction" => &mut s.interactions.seed_seed.static_friction,
        "interactions.seed_seed.rolling_friction" => &mut s.interactions.seed_seed.rolling_friction,
        "interactions.seed_aluminium.restitution" => &mut s.interactions.seed_aluminium.restitution,
        "interactions.seed_aluminium.static_friction" => {
            &mut s.interactions.seed_aluminium.static_friction
        }
        "interactions.seed_aluminium.rolling_friction" => {
            &mut s.interactions.seed_aluminium.rolling_friction
        }
        "effects.cohesion.energy_density" => &mut s.effects.cohesion.energy_density,
        "effects.size_distribution.std_scale" => &mut s.effects.size_distribution.std_scale,
        "effects.rolling_friction.viscous_damping" => {
            &mut s.effects.rolling_friction.viscous_damping
        }
        _ if path.starts_with("geometry.meshes.") => return mesh_parameter_mut(s, path),
        _ => return wall_parameter_mut(s, path),
    })
}

/// `materials.NAME.poisson_ratio` / `.shear_modulus` and
/// `interactions.seed_NAME.restitution` / `.static_friction` / `.rolling_friction` of a
/// wall material of the config's own (`[materials.NAME]`).
fn wall_parameter_mut<'a>(s: &'a mut SceneFile, path: &str) -> Option<&'a mut f64> {
    if let Some(rest) = path.strip_prefix("materials.") {
        let (name, field) = rest.rsplit_once('.')?;
        let m = s.materials.walls.get_mut(name)?;
        return match field {
            "poisson_ratio" => Some(&mut m.poisson_ratio),
            "shear_modulus" => Some(&mut m.shear_modulus),
            _ => None,
        };
    }
    let rest = path.strip_prefix("interactions.")?;
    let (key, field) = rest.rsplit_once('.')?;
    let p = s.interactions.walls.get_mut(key)?;
    match field {
        "restitution" => Some(&mut p.restitution),
        "static_friction" => Some(&mut p.static_friction),
        "rolling_friction" => Some(&mut p.rolling_friction),
        _ => None,
    }
}

/// `geometry.meshes.NAME.scale`, `.motion.rpm`, `.motion.start`, `.motion.stop` and
/// `.yield_force` of the mesh named NAME (a stop or a yield force must be set in the file
/// to be varied).
fn mesh_parameter_mut<'a>(s: &'a mut SceneFile, path: &str) -> Option<&'a mut f64> {
    let rest = path.strip_prefix("geometry.meshes.")?;
    let m = s.geometry.meshes.iter_mut().find(|m| {
        rest.strip_prefix(m.name.as_str())
            .is_some_and(|r| r.starts_with('.'))
    })?;
    let field = &rest[m.name.len() + 1..];
    match (field, &mut m.motion) {
        ("scale", _) => Some(&mut m.scale),
        ("yield_force", _) => m.yield_force.as_mut(),
        ("motion.rpm", Some(MotionSpec::Rotate { rpm, .. })) => Some(rpm),
        (
            "motion.start",
            Some(MotionSpec::Rotate { start, .. } | MotionSpec::Translate { start, .. }),
        ) => Some(start),
        (
            "motion.stop",
            Some(MotionSpec::Rotate { stop, .. } | MotionSpec::Translate { stop, .. }),
        ) => stop.as_mut(),
        _ => None,
    }
}

/// A scene file that passed every rule. Only [`Config::from_toml_str`] and
/// [`Config::load`] make one.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    scene: SceneFile,
    /// Where it came from (a path, or `<embedded ginseng_repose.toml>`).
    pub source: String,
    /// The files the scene reads (its meshes, a packing), each with a digest of its contents (or why
    /// it could not be read), part of [`Config::hash_hex`].
    assets: Vec<(String, String)>,
}

/// The files a scene reads: `rig.cylinder_mesh`, then `geometry.meshes` in order (STL
/// meshes), then `rig.factory.packing` (a dump).
fn asset_files(scene: &SceneFile) -> Vec<String> {
    scene
        .rig
        .cylinder_mesh
        .iter()
        .map(|m| m.file.clone())
        .chain(scene.geometry.meshes.iter().map(|m| m.file.clone()))
        .chain(scene.rig.factory.packing.iter().cloned())
        .collect()
}

/// `files` (as a scene names them, relative to `source`'s folder) with the FNV-1a digest
/// of each one's bytes, or the reason it cannot be read (the run will say so).
fn digest_assets(files: Vec<String>, source: &str) -> Vec<(String, String)> {
    files
        .into_iter()
        .map(|f| {
            let path = resolve(source, &f);
            // The larger of the two limits: each file's own reader applies its own.
            let limit = crate::util::limits::MESH_BYTES.max(crate::util::limits::DUMP_BYTES);
            let d = match crate::util::read_bounded(&path, limit, "scene file") {
                Ok(b) => format!("{:016x}", crate::util::fnv1a64(&b)),
                Err(e) => format!("unreadable: {}", e.reason()),
            };
            (f, d)
        })
        .collect()
}

/// A file a config at `source` names: relative to the config file's folder (the working
/// folder for an embedded config), or absolute.
fn resolve(source: &str, file: &str) -> std::path::PathBuf {
    Path::new(source)
        .parent()
        .filter(|_| !source.starts_with('<'))
        .map(Path::to_path_buf)
        .unwrap_or_default()
        .join(file)
}

impl Config {
    /// A file this config names (a mesh): relative to the config file's folder (the
    /// working folder for an embedded config), or absolute.
    pub fn resolve(&self, file: &str) -> std::path::PathBuf {
        resolve(&self.source, file)
    }

    fn made(scene: SceneFile, source: &str) -> Config {
        let assets = digest_assets(asset_files(&scene), source);
        Config {
            scene,
            source: source.to_string(),
            assets,
        }
    }

    /// Parse and validate TOML text. `source` names it in messages.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Config, ConfigError> {
        let scene: SceneFile = toml::from_str(text).map_err(|e| ConfigError::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })?;
        validate::validate(&scene)?;
        Ok(Config::made(scene, source))
    }

    /// The scene as a JSON value (every field, as serialised), for a config that travels
    /// in a file another process reads back with [`Config::from_scene_json`] (the Slurm
    /// executor's run plans). The round trip keeps [`Config::hash_hex`].
    pub fn scene_json(&self) -> serde_json::Value {
        serde_json::to_value(&self.scene).expect("scene serialises")
    }

    /// Parse and validate a scene written by [`Config::scene_json`]. `source` names it in
    /// messages.
    pub fn from_scene_json(value: serde_json::Value, source: &str) -> Result<Config, ConfigError> {
        let scene: SceneFile = serde_json::from_value(value).map_err(|e| ConfigError::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })?;
        validate::validate(&scene)?;
        Ok(Config::made(scene, source))
    }

    /// Read, parse and validate a file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text =
            crate::util::read_text_bounded(path, crate::util::limits::CONFIG_BYTES, "config")
                .map_err(|e| ConfigError::Io {
                    path: path.display().to_string(),
                    message: e.reason(),
                })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The embedded paper scene.
    pub fn embedded_default() -> Config {
        Self::from_toml_str(GINSENG_REPOSE_TOML, "<embedded ginseng_repose.toml>")
            .expect("the embedded config is valid (tested)")
    }

    /// Load `path`, or the embedded default when `None`.
    pub fn load_or_default(path: Option<&Path>) -> Result<Config, ConfigError> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::embedded_default()),
        }
    }

    /// The validated scene.
    pub fn scene(&self) -> &SceneFile {
        &self.scene
    }

    /// A copy changed by `f`, validated again (a change that breaks a rule is refused).
    pub fn modified(&self, f: impl FnOnce(&mut SceneFile)) -> Result<Config, ConfigError> {
        let mut scene = self.scene.clone();
        f(&mut scene);
        validate::validate(&scene)?;
        let files = asset_files(&scene);
        let same = files.len() == self.assets.len()
            && files.iter().zip(&self.assets).all(|(f, (g, _))| f == g);
        Ok(Config {
            assets: if same {
                self.assets.clone()
            } else {
                digest_assets(files, &self.source)
            },
            scene,
            source: self.source.clone(),
        })
    }

    /// Whether a dotted field path of the scene, as `with_settings` takes it
    /// (`meter.factory.count`, `meter.fill_zone_deg.1`), names a number: one the scene holds,
    /// or an optional numeric field left at its default (`meter.strike_off_angle_deg`).
    pub fn has_numeric_field(&self, path: &str) -> bool {
        let mut json = self.scene_json();
        let keys: Vec<&str> = path.split('.').collect();
        let mut node = &mut json;
        for (depth, key) in keys.iter().enumerate() {
            node = match node {
                serde_json::Value::Object(m) if !m.contains_key(*key) => {
                    // Absent: a field at its default if a number there fits the scene.
                    if depth + 1 != keys.len() {
                        return false;
                    }
                    m.insert(key.to_string(), serde_json::json!(1));
                    return serde_json::from_value::<SceneFile>(json).is_ok();
                }
                serde_json::Value::Object(m) => m.get_mut(*key).expect("present"),
                serde_json::Value::Array(v) => match key.parse::<usize>() {
                    Ok(i) if i < v.len() => &mut v[i],
                    _ => return false,
                },
                _ => return false,
            };
        }
        node.is_number()
    }

    /// A copy with `PATH=VALUE` assignments applied (`gpudem run --set`): any field of the
    /// scene by its dotted TOML path (`rig.cylinder_height=0.18`, `rig.factory.count=822`,
    /// `simulation.pile_hold_time=1.0`, `effects.rolling_friction.model=...`; an element of
    /// a list by its index: `meter.fill_zone_deg.0=-60`). VALUE is
    /// read as JSON where it parses (a number, `true`, `false`, a quoted string) and as a
    /// string otherwise; a field that takes a number is given a number. The result passes
    /// every rule again. Refused, with the path and the rule: an assignment without `=`, a
    /// path whose sections do not exist, a field the scene does not have, a value of the
    /// wrong type, a value that breaks a rule.
    pub fn with_settings(&self, assignments: &[String]) -> Result<Config, ConfigError> {
        if assignments.is_empty() {
            return Ok(self.clone());
        }
        let bad = |path: &str, value: &str, rule: String| {
            ConfigError::Invalid(vec![Violation {
                path: path.to_string(),
                value: value.to_string(),
                rule,
            }])
        };
        let mut json = self.scene_json();
        for a in assignments {
            let Some((path, text)) = a.split_once('=') else {
                return Err(bad(a, "", "--set takes PATH=VALUE (no `=`)".into()));
            };
            let (path, text) = (path.trim(), text.trim());
            let keys: Vec<&str> = path.split('.').collect();
            if path.is_empty() || keys.iter().any(|k| k.is_empty()) {
                return Err(bad(path, text, "not a dotted field path".into()));
            }
            let value: serde_json::Value = serde_json::from_str(text)
                .unwrap_or_else(|_| serde_json::Value::String(text.to_string()));
            let mut node = &mut json;
            for (depth, key) in keys[..keys.len() - 1].iter().enumerate() {
                let section = keys[..=depth].join(".");
                node = match node {
                    serde_json::Value::Object(m) => m.get_mut(*key).ok_or_else(|| {
                        bad(path, text, format!("the scene has no section `{section}`"))
                    })?,
                    serde_json::Value::Array(v) => {
                        let i: usize = key.parse().map_err(|_| {
                            bad(
                                path,
                                text,
                                format!("`{section}` is a list: index it by number"),
                            )
                        })?;
                        let n = v.len();
                        v.get_mut(i).ok_or_else(|| {
                            bad(
                                path,
                                text,
                                format!("`{section}`: index {i} of a list of {n}"),
                            )
                        })?
                    }
                    _ => {
                        return Err(bad(
                            path,
                            text,
                            format!("`{section}` is a value, not a section"),
                        ));
                    }
                };
            }
            let last = keys[keys.len() - 1];
            // An element of a list of numbers (`meter.fill_zone_deg.1`) by its index.
            if let serde_json::Value::Array(v) = node {
                let section = keys[..keys.len() - 1].join(".");
                let n = v.len();
                let Some(old) = last.parse::<usize>().ok().and_then(|i| v.get_mut(i)) else {
                    return Err(bad(
                        path,
                        text,
                        format!(
                            "`{section}` is a list of {n}: index it by 0-{}",
                            n.max(1) - 1
                        ),
                    ));
                };
                if !(old.is_number() && value.is_number()) {
                    return Err(bad(
                        path,
                        text,
                        format!("the element holds {old}: give a number"),
                    ));
                }
                *old = value;
                if let Err(e) = serde_json::from_value::<SceneFile>(json.clone()) {
                    return Err(bad(path, text, format!("does not fit the scene: {e}")));
                }
                continue;
            }
            let serde_json::Value::Object(m) = node else {
                return Err(bad(path, text, "its parent is not a section".into()));
            };
            if let Some(old) = m.get(last) {
                let fits = matches!(
                    (old, &value),
                    (serde_json::Value::Number(_), serde_json::Value::Number(_))
                        | (serde_json::Value::Bool(_), serde_json::Value::Bool(_))
                        | (serde_json::Value::String(_), serde_json::Value::String(_))
                        | (serde_json::Value::Null, _)
                );
                if !fits {
                    return Err(bad(
                        path,
                        text,
                        format!("the field holds {old}: give a value of that type"),
                    ));
                }
            }
            m.insert(last.to_string(), value);
            // Each assignment checked on its own, so that a refusal names it.
            if let Err(e) = serde_json::from_value::<SceneFile>(json.clone()) {
                return Err(bad(path, text, format!("does not fit the scene: {e}")));
            }
        }
        let source = self.source.clone();
        let scene: SceneFile = serde_json::from_value(json).expect("checked per assignment");
        validate::validate(&scene)?;
        Ok(Config::made(scene, &source))
    }

    /// A copy whose named files (`rig.cylinder_mesh`, `geometry.meshes`,
    /// `rig.factory.packing`) are absolute paths, so that its text read from anywhere names
    /// the same files (canonical where the file exists).
    pub fn with_absolute_files(&self) -> Result<Config, ConfigError> {
        let abs = |f: &str| {
            let p = self.resolve(f);
            let p = std::fs::canonicalize(&p)
                .unwrap_or_else(|_| std::env::current_dir().map(|d| d.join(&p)).unwrap_or(p));
            p.display().to_string()
        };
        self.modified(|s| {
            if let Some(m) = &mut s.rig.cylinder_mesh {
                m.file = abs(&m.file);
            }
            for m in &mut s.geometry.meshes {
                m.file = abs(&m.file);
            }
            if let Some(p) = &mut s.rig.factory.packing {
                *p = abs(p);
            }
        })
    }

    /// A copy with a calibration's parameters applied: `calibration.json`'s
    /// `final_parameters` (config path -> value), as `gpudem calibrate` writes it. Refused
    /// with the file and the path: a file that is not a calibration, a parameter this scene
    /// does not have, a value that breaks a rule.
    pub fn with_calibration(&self, file: &Path) -> Result<Config, ConfigError> {
        let io = |message: String| ConfigError::Io {
            path: file.display().to_string(),
            message,
        };
        let text = crate::util::read_text_bounded(
            file,
            crate::util::limits::CONFIG_BYTES * 64,
            "calibration",
        )
        .map_err(|e| io(e.reason()))?;
        let json: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| io(format!("not JSON: {e}")))?;
        let Some(params) = json.get("final_parameters").and_then(|p| p.as_object()) else {
            return Err(io(
                "no `final_parameters` object: not a calibration.json of `gpudem calibrate`".into(),
            ));
        };
        let mut cfg = self.clone();
        for (path, v) in params {
            let Some(v) = v.as_f64() else {
                return Err(ConfigError::Invalid(vec![Violation {
                    path: format!("{}: final_parameters.{path}", file.display()),
                    value: v.to_string(),
                    rule: "not a number".into(),
                }]));
            };
            cfg = cfg.with_model_parameter(path, v).map_err(|e| match e {
                ConfigError::Invalid(v) => ConfigError::Invalid(
                    v.into_iter()
                        .map(|mut x| {
                            x.path = format!("{}: final_parameters.{}", file.display(), x.path);
                            x
                        })
                        .collect(),
                ),
                e => e,
            })?;
        }
        Ok(cfg)
    }

    /// A copy with one calibratable parameter (see [`CALIBRATABLE_PARAMETERS`]) set.
    pub fn with_parameter(&self, path: &str, value: f64) -> Result<Config, ConfigError> {
        if !CALIBRATABLE_PARAMETERS.contains(&path) {
            return Err(ConfigError::Invalid(vec![Violation {
                path: path.to_string(),
                value: value.to_string(),
                rule: format!(
                    "not a calibratable parameter ({})",
                    CALIBRATABLE_PARAMETERS.join(", ")
                ),
            }]));
        }
        self.with_model_parameter(path, value)
    }

    /// A copy with any numeric model parameter set: the calibratable ones, the effect
    /// strengths `effects.cohesion.energy_density`, `effects.size_distribution.std_scale`
    /// and `effects.rolling_friction.viscous_damping`,
    /// a mesh's `geometry.meshes.NAME.scale` / `.motion.rpm` / `.motion.start` /
    /// `.motion.stop` / `.yield_force`, and a wall material's own `materials.NAME.poisson_ratio` /
    /// `.shear_modulus` and `interactions.seed_NAME.restitution` / `.static_friction` /
    /// `.rolling_friction`.
    pub fn with_model_parameter(&self, path: &str, value: f64) -> Result<Config, ConfigError> {
        let mut probe = self.scene.clone();
        if parameter_mut(&mut probe, path).is_none() {
            return Err(ConfigError::Invalid(vec![Violation {
                path: path.to_string(),
                value: value.to_string(),
                rule: "not a numeric model parameter".into(),
            }]));
        }
        self.modified(|s| *parameter_mut(s, path).expect("checked") = value)
    }

    /// The current value of a calibratable parameter.
    pub fn parameter(&self, path: &str) -> Option<f64> {
        let mut s = self.scene.clone();
        parameter_mut(&mut s, path).map(|v| *v)
    }

    /// A stable 64-bit FNV-1a hash of [`Config::canonical_form`], to tie results (run
    /// stores, `result.json`) to a config: the same scene gives the same hash whatever its
    /// file's layout, comments, key order or number spelling, and whatever the TOML or JSON
    /// crates' formatting.
    pub fn hash_hex(&self) -> String {
        format!(
            "{:016x}",
            crate::util::fnv1a64(self.canonical_form().as_bytes())
        )
    }

    /// The scene in a canonical form of gpudem's own: a version line
    /// (`gpudem-config-v{CONFIG_HASH_VERSION}`), then the serialised scene as JSON with the
    /// keys of every table sorted, no whitespace, integers in decimal and floats in Rust's
    /// shortest round-trip exponent form (`1.66e6`). Defaults that are not serialised
    /// (options added later) stay out of it, so older configs keep their identity.
    pub fn canonical_form(&self) -> String {
        let v = serde_json::to_value(&self.scene).expect("scene serialises");
        let mut out = format!("gpudem-config-v{CONFIG_HASH_VERSION}\n");
        canonical_json(&v, &mut out);
        // The files it reads, by content: a mesh changed in place is another scene.
        for (file, digest) in &self.assets {
            out.push_str(&format!(
                "\nasset {}: {digest}",
                serde_json::to_string(file).expect("a string serialises")
            ));
        }
        out
    }
}

/// Version of [`Config::canonical_form`]; change it only with the form (every stored run
/// identity changes with it).
pub const CONFIG_HASH_VERSION: u32 = 1;

fn canonical_json(v: &serde_json::Value, out: &mut String) {
    use serde_json::Value;
    match v {
        Value::Null => out.push_str("null"),
        Value::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                out.push_str(&i.to_string());
            } else if let Some(u) = n.as_u64() {
                out.push_str(&u.to_string());
            } else {
                let f = n.as_f64().expect("a JSON number is i64, u64 or f64");
                out.push_str(&format!("{f:e}"));
            }
        }
        Value::String(s) => out.push_str(&serde_json::to_string(s).expect("a string serialises")),
        Value::Array(a) => {
            out.push('[');
            for (k, x) in a.iter().enumerate() {
                if k > 0 {
                    out.push(',');
                }
                canonical_json(x, out);
            }
            out.push(']');
        }
        Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            out.push('{');
            for (k, key) in keys.iter().enumerate() {
                if k > 0 {
                    out.push(',');
                }
                out.push_str(&serde_json::to_string(key).expect("a string serialises"));
                out.push(':');
                canonical_json(&m[*key], out);
            }
            out.push('}');
        }
    }
}
