//! The paper's lifting-cylinder rig as a scene: aluminium plate (z = 0), open aluminium
//! cylinder standing on it, and a dynamic particle factory just above the cylinder.

use super::factory::{Factory, Region, SizeSampler};
use super::template::{Layout, inscribed_layout, layout_template, seed_spheres, surface_deviation};
use crate::config::{Config, ShapeLayout, ShapeMatch};
use crate::physics::contact::{LawOptions, PairParams};
use crate::physics::time_scales::rayleigh_time;
use crate::state::{Wall, World};
use glam::Vec3;

/// How the mean seed's clump compares with the seed it stands for (reported in
/// `result.json` as `template`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct TemplateFit {
    /// The rule (`effects.shape.match`).
    #[serde(rename = "match")]
    pub match_: String,
    /// Spheres per clump.
    pub spheres: u32,
    /// Their layout (`effects.shape.layout`).
    #[serde(default)]
    pub layout: String,
    /// Largest distance between the mean seed's surface and its clump's (sampled; see
    /// `template::surface_deviation`), m (before any `measured_mass` scaling).
    #[serde(default)]
    pub surface_deviation_m: f64,
    /// Smallest sphere radius of the mean clump, m.
    #[serde(default)]
    pub smallest_radius_m: f64,
    /// Linear scale on the template (1 unless `measured_mass`).
    pub size_scale: f64,
    /// Volume of the mean clump (sphere union, after scaling), m^3.
    pub clump_volume_m3: f64,
    /// Volume of the shape it approximates (pi/4 L W T, mean sizes), m^3.
    pub shape_volume_m3: f64,
    /// clump / shape - 1.
    pub volume_error: f64,
    /// Mass of the mean clump, kg.
    pub clump_mass_kg: f64,
    /// Measured mean seed mass (thousand-seed weight / 1000), kg.
    pub measured_mass_kg: f64,
    /// clump / measured - 1.
    pub mass_error: f64,
    /// The density the clumps are given, kg/m^3 (the particle density, or the effective
    /// one of `measured_mass_density`).
    pub effective_density_kg_m3: f64,
}

/// A built rig.
pub struct Rig {
    /// The world, with plate and cylinder.
    pub world: World,
    /// The factory.
    pub factory: Factory,
    /// The cylinder: which wall or mesh wall of `world` it is.
    pub cylinder: CylinderWall,
    /// Inner radius, m.
    pub inner_radius: f32,
    /// Cylinder height, m.
    pub height: f32,
    /// Linear scale applied to every template (1 for "extents"; see `ShapeMatch`).
    pub size_scale: f64,
    /// Mass of the mean-size template after scaling, kg.
    pub mean_seed_mass: f64,
    /// Which rule fixed the templates' size.
    pub shape_match: ShapeMatch,
    /// The mean seed's template against the shape and the measured seed.
    pub template: TemplateFit,
    /// Largest sphere radius any seed of this rig can have, m (the templates of the
    /// extreme sizes; sizes the GPU grid cells).
    pub max_sphere_radius: f32,
}

/// Where a rig's cylinder is in its world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CylinderWall {
    /// The analytic tube, `world.walls[k]`.
    Analytic(usize),
    /// A mesh (`rig.cylinder_mesh`), `world.meshes[k]`.
    Mesh(usize),
}

impl CylinderWall {
    /// Start lifting it at time `t`, s, at `speed`, m/s.
    pub fn start_lift(self, world: &mut World, t: f64, speed: f64) {
        match self {
            CylinderWall::Analytic(k) => {
                if let Wall::Cylinder { start_time, .. } = &mut world.walls[k] {
                    *start_time = t as f32;
                }
            }
            CylinderWall::Mesh(k) => {
                world.meshes[k].motion = crate::state::MeshMotion::Translate {
                    velocity: Vec3::new(0.0, 0.0, speed as f32),
                    start: t,
                    stop: f64::INFINITY,
                };
            }
        }
    }

    /// Take it out of the world.
    pub fn remove(self, world: &mut World) {
        match self {
            CylinderWall::Analytic(k) => {
                world.walls.remove(k);
            }
            CylinderWall::Mesh(k) => {
                world.meshes.remove(k);
            }
        }
    }
}

/// The mesh of `rig.cylinder_mesh`, read from its file (relative to the config's folder)
/// and checked against the rig's cylinder dimensions: its bounds must be the tube's
/// (outer diameter and height within 2 %, the axis within 2 % of the diameter of the
/// origin, the bottom at z = 0), since those dimensions define the measurement volume.
fn cylinder_mesh(
    cfg: &Config,
    m: &crate::config::MeshFile,
) -> Result<crate::physics::triangle::TriMesh, String> {
    let rig = &cfg.scene().rig;
    let path = cfg.resolve(&m.file);
    let mesh = super::stl::load(&path, units(m.units), &Default::default())
        .map_err(|e| format!("rig.cylinder_mesh: {e}"))?;
    let (lo, hi) = mesh.bounds();
    let d_out = rig.cylinder_inner_diameter + 2.0 * rig.cylinder_wall_thickness;
    let span = hi - lo;
    let centre = (hi + lo) * 0.5;
    let checks = [
        ("its x extent", f64::from(span.x), d_out, 0.02 * d_out),
        ("its y extent", f64::from(span.y), d_out, 0.02 * d_out),
        (
            "its height",
            f64::from(span.z),
            rig.cylinder_height,
            0.02 * rig.cylinder_height,
        ),
        ("its axis x", f64::from(centre.x), 0.0, 0.02 * d_out),
        ("its axis y", f64::from(centre.y), 0.0, 0.02 * d_out),
        (
            "its bottom z",
            f64::from(lo.z),
            0.0,
            0.02 * rig.cylinder_height,
        ),
    ];
    for (what, got, want, tol) in checks {
        if (got - want).abs() > tol {
            return Err(format!(
                "rig.cylinder_mesh: {}: {what} is {got:.5} m, the rig's cylinder has {want:.5} m (within {tol:.5} m): the mesh must stand on the plate at the origin with the rig's outer diameter (inner diameter + 2 x wall thickness) and height",
                path.display()
            ));
        }
    }
    Ok(mesh)
}

fn units(u: crate::config::MeshUnits) -> super::stl::Units {
    match u {
        crate::config::MeshUnits::Metre => super::stl::Units::Metre,
        crate::config::MeshUnits::Millimetre => super::stl::Units::Millimetre,
    }
}

/// The mesh wall of `geometry.meshes[k]`: its STL read, placed by its transform, with its
/// motion; the grid's cells `cell` m.
pub fn mesh_wall(cfg: &Config, k: usize, cell: f32) -> Result<crate::state::MeshWall, String> {
    use crate::config::MotionSpec;
    use crate::state::MeshMotion;
    let spec = &cfg.scene().geometry.meshes[k];
    let place = super::stl::Transform {
        scale: spec.scale,
        rotate_deg: spec.rotate_deg,
        translate: spec.translate,
    };
    let mesh = super::stl::load(&cfg.resolve(&spec.file), units(spec.units), &place)
        .map_err(|e| format!("geometry.meshes[{k}] ({}): {e}", spec.name))?;
    let v = |a: [f64; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
    let motion = match &spec.motion {
        None => MeshMotion::Fixed,
        Some(MotionSpec::Translate {
            velocity,
            start,
            stop,
        }) => MeshMotion::Translate {
            velocity: v(*velocity),
            start: *start,
            stop: stop.unwrap_or(f64::INFINITY),
        },
        Some(MotionSpec::Rotate {
            axis,
            center,
            rpm,
            start,
            stop,
        }) => MeshMotion::Rotate {
            axis: v(*axis).normalize(),
            center: v(*center),
            omega: (rpm * std::f64::consts::TAU / 60.0) as f32,
            start: *start,
            stop: stop.unwrap_or(f64::INFINITY),
        },
    };
    let mut wall = crate::state::MeshWall::new(&spec.name, mesh, motion, cell);
    // Aluminium is the world's seed-wall pair; another material has its own.
    if spec.material != "aluminium" {
        let s = cfg.scene();
        let (m, c) = s.wall_material(&spec.material).ok_or_else(|| {
            format!(
                "geometry.meshes[{k}] ({}): material {:?} has no [materials.{1}] or [interactions.seed_{1}]",
                spec.name, spec.material
            )
        })?;
        wall.pair = Some(seed_against(s, m, c));
    }
    wall.yield_force = spec.yield_force.unwrap_or(0.0) as f32;
    Ok(wall)
}

/// The seeds of a scene and the world they fall into, before any rig: the templates'
/// layout, size rule and density, the time step from the smallest sphere any seed can
/// have, and a world with the contact laws and the floor (the plate, z = 0).
pub struct SeedModel {
    /// The world: laws, time step, gravity, the floor.
    pub world: World,
    /// Seed sizes (Table 1, with the size-distribution effect).
    pub sizes: SizeSampler,
    /// The templates' layout.
    pub layout: Layout,
    /// Spheres per seed.
    pub spheres_per_seed: u32,
    /// The density the clumps are given, kg/m^3.
    pub density: f64,
    /// Linear scale on every template.
    pub size_scale: f64,
    /// The mean seed's clump against its shape and the measured seed.
    pub template: TemplateFit,
    /// Largest sphere radius any seed can have, m (with 2 % margin).
    pub max_sphere_radius: f32,
    /// Largest seed's bounding radius (centre of mass to its farthest sphere surface), m,
    /// after the size scale.
    pub max_bound: f64,
}

impl SeedModel {
    /// The model of `cfg`'s seeds.
    pub fn of(cfg: &Config) -> Result<SeedModel, String> {
        let s = cfg.scene();
        let m = &s.materials;
        let (pp, pw, opt) = contact_laws(s);
        let n = s.effects.shape.spheres_per_seed;
        let p = &s.particles;
        let layout = match s.effects.shape.layout {
            ShapeLayout::Ring => Layout::Ring(n),
            ShapeLayout::Inscribed => Layout::Fitted(std::sync::Arc::new(
                inscribed_layout(p.length.mean, p.width.mean, p.thickness.mean, n)
                    .map_err(|e| e.to_string())?,
            )),
        };
        let (template, size_scale, density) = template_fit(s, &layout)?;
        // Time step from the smallest sphere any seed can have.
        let smallest = layout_template(
            p.length.min,
            p.width.min.min(p.length.min),
            p.thickness.min,
            &layout,
            m.seed.density,
            24,
        )
        .map_err(|e| e.to_string())?;
        let rmin = smallest
            .elements
            .iter()
            .map(|e| f64::from(e.radius))
            .fold(f64::INFINITY, f64::min)
            * size_scale;
        let (max_sphere_radius, max_bound) = size_extremes(p, &layout, m.seed.density)?;
        let max_sphere_radius = (max_sphere_radius * size_scale * 1.02) as f32;
        let dt = s.simulation.time_step_rayleigh_fraction
            * rayleigh_time(rmin, density, m.seed.shear_modulus, m.seed.poisson_ratio);
        let g = s.simulation.gravity;
        let mut world = World::new(
            Vec3::new(g[0] as f32, g[1] as f32, g[2] as f32),
            dt as f32,
            pp,
            pw,
            opt,
        );
        world.walls.push(Wall::Plane {
            point: Vec3::ZERO,
            normal: Vec3::Z,
        });
        let sizes = SizeSampler {
            length: p.length,
            width: p.width,
            thickness: p.thickness,
            std_scale: if s.effects.size_distribution.enabled {
                s.effects.size_distribution.std_scale
            } else {
                0.0
            },
        };
        Ok(SeedModel {
            world,
            sizes,
            layout,
            spheres_per_seed: n,
            density,
            size_scale,
            template,
            max_sphere_radius,
            max_bound: max_bound * size_scale,
        })
    }

    /// Move the world out, leaving an empty one with the same settings.
    pub fn take_world(&mut self) -> World {
        self.world.take()
    }

    /// A factory pouring `count` of these seeds at `rate` per second into `region`,
    /// falling at 1 m/s, with `seed` for every random choice.
    pub fn factory(&self, region: Region, rate: f64, count: u32, seed: u64) -> Factory {
        let mut factory = Factory::new(
            region,
            rate,
            count,
            self.sizes,
            self.spheres_per_seed,
            self.density,
            seed,
        );
        factory.size_scale = self.size_scale;
        factory.layout = self.layout.clone();
        factory.velocity = Vec3::new(0.0, 0.0, -1.0);
        factory
    }
}

/// The spheres of `rig.factory.packing` (`file`, a text dump), checked against the rig:
/// as many as `rig.factory.count`, none larger than the seed model's largest sphere
/// (`max_radius`, m: the contact search is sized for it), and none into the plate or the
/// cylinder's wall by more than a tenth of its radius (a dump of a settled bed overlaps
/// its walls by far less).
fn packing(cfg: &Config, file: &str, max_radius: f32) -> Result<Vec<(Vec3, f32)>, String> {
    let s = cfg.scene();
    let rig = &s.rig;
    let path = cfg.resolve(file);
    let at = |e: String| format!("rig.factory.packing ({}): {e}", path.display());
    let bytes = crate::util::read_bounded(&path, crate::util::limits::DUMP_BYTES, "dump")
        .map_err(|e| at(e.to_string()))?;
    let text = String::from_utf8(bytes).map_err(|_| at("not UTF-8 text".into()))?;
    let spheres = crate::measure::bed::read_dump(&text, s.materials.seed.density).map_err(at)?;
    if spheres.len() != rig.factory.count as usize {
        return Err(at(format!(
            "holds {} spheres, rig.factory.count is {} (they must be equal)",
            spheres.len(),
            rig.factory.count
        )));
    }
    let (ri, th, h) = (
        (rig.cylinder_inner_diameter / 2.0) as f32,
        rig.cylinder_wall_thickness as f32,
        rig.cylinder_height as f32,
    );
    for (k, d) in spheres.iter().enumerate() {
        let (p, r) = (d.pos, d.radius);
        if r > max_radius * 1.001 {
            return Err(at(format!(
                "sphere {} has radius {r} m, above the seed model's sphere ({max_radius} m)",
                k + 1
            )));
        }
        // The wall's section is the rectangle ri <= rho <= ri + th, 0 <= z <= h.
        let rho = p.truncate().length();
        let d_rho = (ri - rho).max(rho - ri - th).max(0.0);
        let d_z = (p.z - h).max(-p.z).max(0.0);
        let into_wall = if d_rho == 0.0 && d_z == 0.0 {
            r + (rho - ri).min(ri + th - rho)
        } else {
            r - d_rho.hypot(d_z)
        };
        let into_plate = r - p.z;
        if into_wall > 0.1 * r || into_plate > 0.1 * r {
            return Err(at(format!(
                "sphere {} at ({:.5}, {:.5}, {:.5}) m overlaps the {} by {:.2e} m, more than a tenth of its radius {r} m",
                k + 1,
                p.x,
                p.y,
                p.z,
                if into_wall > into_plate {
                    "cylinder's wall"
                } else {
                    "plate"
                },
                into_wall.max(into_plate)
            )));
        }
    }
    Ok(spheres.iter().map(|d| (d.pos, d.radius)).collect())
}

/// Every mesh wall of `geometry.meshes`, in order, with grid cells of `cell` m.
pub fn mesh_walls(cfg: &Config, cell: f32) -> Result<Vec<crate::state::MeshWall>, String> {
    (0..cfg.scene().geometry.meshes.len())
        .map(|k| mesh_wall(cfg, k, cell))
        .collect()
}

/// Build the rig from a config with `seed` for every random choice.
pub fn build(cfg: &Config, seed: u64) -> Result<Rig, String> {
    let s = cfg.scene();
    let mut model = SeedModel::of(cfg)?;
    let max_sphere_radius = model.max_sphere_radius;
    let mut world = model.take_world();
    let p = &s.particles;
    let rig = &s.rig;
    let (ri, h) = (
        (rig.cylinder_inner_diameter / 2.0) as f32,
        rig.cylinder_height as f32,
    );
    // The scene's meshes before a mesh cylinder: removing the cylinder after the lift then
    // leaves their triangle numbers (their contacts' history keys) as they were.
    world
        .meshes
        .extend(mesh_walls(cfg, 2.0 * max_sphere_radius)?);
    let cylinder = match &rig.cylinder_mesh {
        None => {
            world.walls.push(Wall::Cylinder {
                axis: [0.0, 0.0],
                z0: 0.0,
                height: h,
                inner_radius: ri,
                thickness: rig.cylinder_wall_thickness as f32,
                velocity: Vec3::new(0.0, 0.0, rig.lift_speed as f32),
                start_time: f32::INFINITY,
            });
            CylinderWall::Analytic(world.walls.len() - 1)
        }
        Some(m) => {
            world.meshes.push(crate::state::MeshWall::new(
                "cylinder",
                cylinder_mesh(cfg, m)?,
                crate::state::MeshMotion::Fixed,
                2.0 * max_sphere_radius,
            ));
            CylinderWall::Mesh(world.meshes.len() - 1)
        }
    };
    // Factory: a cylindrical volume right above the rim, as in the paper ("the particle
    // factory was set up above the cylinder"), 40 % of the cylinder's height tall (at least
    // three seed lengths), so a fill that overflows spills over the rim. A funnel: a
    // narrower region (`region_radius`) higher up (`drop_height`).
    let region_h = (h * 0.4).max(3.0 * p.length.max as f32);
    let region = Region::Cylinder {
        axis: [0.0, 0.0],
        z0: h + rig.factory.drop_height.unwrap_or(0.001) as f32,
        radius: rig
            .factory
            .region_radius
            .unwrap_or_else(|| default_region_radius(f64::from(ri), model.max_bound))
            as f32,
        height: region_h,
    };
    let mut factory = model.factory(region, rig.factory.rate, rig.factory.count, seed);
    if let Some(file) = &rig.factory.packing {
        factory.packing = packing(cfg, file, max_sphere_radius)?;
    }
    Ok(Rig {
        world,
        factory,
        cylinder,
        inner_radius: ri,
        height: h,
        size_scale: model.size_scale,
        mean_seed_mass: model.template.clump_mass_kg,
        shape_match: s.effects.shape.match_,
        template: model.template,
        max_sphere_radius,
    })
}

/// The seed's contact parameters against wall material `wall` with coefficients `c`,
/// with the effects switched on (rolling friction; cohesion where it reaches the walls).
fn seed_against(
    s: &crate::config::SceneFile,
    wall: &crate::config::Material,
    c: &crate::config::PairCoefficients,
) -> PairParams {
    let coh = &s.effects.cohesion;
    PairParams::new(
        &s.materials.seed,
        wall,
        c,
        s.effects.rolling_friction.enabled,
    )
    .with_cohesion(if coh.enabled && coh.walls {
        coh.energy_density
    } else {
        0.0
    })
}

/// The seed-seed and seed-wall contact parameters and the law's options, from the
/// materials, interactions and the effects switched on (rolling friction, cohesion).
fn contact_laws(s: &crate::config::SceneFile) -> (PairParams, PairParams, LawOptions) {
    let m = &s.materials;
    let rolling = s.effects.rolling_friction.enabled;
    let coh = &s.effects.cohesion;
    let pp = PairParams::new(&m.seed, &m.seed, &s.interactions.seed_seed, rolling)
        .with_cohesion(if coh.enabled { coh.energy_density } else { 0.0 });
    let pw = seed_against(s, &m.aluminium, &s.interactions.seed_aluminium);
    let opt = LawOptions {
        rolling_model: s.effects.rolling_friction.model,
        rolling_radius: s.effects.rolling_friction.radius,
        rolling_torsion: s.effects.rolling_friction.torsion,
        clamp_attractive: s.contact.clamp_attractive_normal_force,
        tangential_limit: s.contact.tangential_limit,
        rolling_damping: s.effects.rolling_friction.viscous_damping as f32,
    };
    (pp, pw, opt)
}

/// The mean seed's template against the shape and the measured seed (volume, mass and
/// surface errors), with the size scale and the effective density the shape's `match`
/// rule gives.
fn template_fit(
    s: &crate::config::SceneFile,
    layout: &Layout,
) -> Result<(TemplateFit, f64, f64), String> {
    let (m, p) = (&s.materials, &s.particles);
    let n = s.effects.shape.spheres_per_seed;
    let mean = layout_template(
        p.length.mean,
        p.width.mean,
        p.thickness.mean,
        layout,
        m.seed.density,
        48,
    )
    .map_err(|e| e.to_string())?;
    let mean_spheres = seed_spheres(p.length.mean, p.width.mean, p.thickness.mean, layout)
        .map_err(|e| e.to_string())?;
    let (deviation, _) =
        surface_deviation(&mean_spheres, p.length.mean, p.width.mean, p.thickness.mean);
    let measured_mass = s.measured.thousand_seed_weight / 1000.0;
    let (size_scale, density) = match s.effects.shape.match_ {
        ShapeMatch::Extents => (1.0, m.seed.density),
        ShapeMatch::MeasuredMass => ((measured_mass / mean.mass).cbrt(), m.seed.density),
        ShapeMatch::MeasuredMassDensity => (1.0, m.seed.density * measured_mass / mean.mass),
    };
    let clump_volume = mean.volume * size_scale.powi(3);
    let template = TemplateFit {
        match_: s.effects.shape.match_.name().into(),
        spheres: n,
        layout: s.effects.shape.layout.name().into(),
        surface_deviation_m: deviation,
        smallest_radius_m: mean
            .elements
            .iter()
            .map(|e| f64::from(e.radius))
            .fold(f64::INFINITY, f64::min),
        size_scale,
        clump_volume_m3: clump_volume,
        shape_volume_m3: mean.shape_volume,
        volume_error: clump_volume / mean.shape_volume - 1.0,
        clump_mass_kg: clump_volume * density,
        measured_mass_kg: measured_mass,
        mass_error: clump_volume * density / measured_mass - 1.0,
        effective_density_kg_m3: density,
    };
    Ok((template, size_scale, density))
}

/// Over the extreme sizes (every corner of the length, width and thickness ranges): the
/// largest sphere radius of a template and the largest bounding radius (centre of mass to
/// the farthest sphere surface), m, before any size scale.
fn size_extremes(
    p: &crate::config::Particles,
    layout: &Layout,
    density: f64,
) -> Result<(f64, f64), String> {
    let mut max_sphere_radius = 0.0f64;
    // The largest seed's bounding radius (centre of mass to the farthest sphere surface), m.
    let mut max_bound = 0.0f64;
    for l in [p.length.min, p.length.max] {
        for wd in [p.width.min, p.width.max] {
            for t in [p.thickness.min, p.thickness.max] {
                let mut d = [l, wd, t];
                d.sort_by(|a, b| b.total_cmp(a));
                let tpl = layout_template(d[0], d[1], d[2], layout, density, 16)
                    .map_err(|e| e.to_string())?;
                for e in &tpl.elements {
                    max_sphere_radius = max_sphere_radius.max(f64::from(e.radius));
                    let reach = Vec3::from_array(e.offset).length() + e.radius;
                    max_bound = max_bound.max(f64::from(reach));
                }
            }
        }
    }
    Ok((max_sphere_radius, max_bound))
}

/// The factory region's radius when `rig.factory.region_radius` is not set, m: the bore's
/// radius less one seed size (the largest seed's bounding diameter `2 bound`), so that a
/// seed knocked sideways in the air above the rim by up to a seed's size still falls into
/// the bore instead of onto the rim or over it (issue 14 item 9: with the region as wide
/// as the bore, 32-107 of 1400 spheres spilled in a 250 mm cylinder, in gpudem and in
/// LIGGGHTS alike). Where that leaves no room for a seed's centre (a bore narrower than
/// about two seed sizes, e.g. the quick rig), the region is the bore itself and spilled
/// seeds are reported as such. `inner_radius`: the bore's, m; `bound`: the largest seed's
/// bounding radius (centre of mass to its farthest sphere surface), m.
pub fn default_region_radius(inner_radius: f64, bound: f64) -> f64 {
    let narrowed = inner_radius - 2.0 * bound;
    if narrowed - bound >= bound {
        narrowed
    } else {
        inner_radius
    }
}

impl Rig {
    /// Move the world out (for an engine to step), leaving an empty one with the same
    /// settings in its place.
    pub fn take_world(&mut self) -> World {
        self.world.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig_with(m: ShapeMatch) -> Rig {
        let cfg = Config::embedded_default()
            .modified(|s| s.effects.shape.match_ = m)
            .unwrap();
        build(&cfg, 1).unwrap()
    }

    fn region_radius(r: &Rig) -> f32 {
        match r.factory.region {
            Region::Cylinder { radius, .. } => radius,
            Region::Box { .. } => panic!("the rig's factory is a cylinder"),
        }
    }

    /// The factory's default region is a seed size inside the bore where the bore is wide
    /// enough (the paper's 33 mm: 16.5 mm less the largest seed's bounding diameter, 2 x
    /// 3.44 mm), the bore itself where it is not (the quick rig's 16.3 mm), and an explicit
    /// `region_radius` (a funnel) wins over both.
    #[test]
    fn the_factory_region_keeps_a_seed_size_inside_a_wide_bore_only() {
        let wide = build(&Config::embedded_default(), 1).unwrap();
        let r = f64::from(region_radius(&wide));
        let ri = f64::from(wide.inner_radius);
        assert!((ri - 0.0165).abs() < 1e-9);
        // 2 x the bounding radius of a 6.88 x 5.53 x 4.02 mm seed (half its length plus a
        // little: its end spheres reach the ends of the ellipse).
        assert!(
            (ri - r) > 6.5e-3 && (ri - r) < 7.5e-3,
            "region {r} in bore {ri}"
        );
        let quick_cfg = Config::embedded_default()
            .modified(crate::scene::quick::apply)
            .unwrap();
        let quick = build(&quick_cfg, 1).unwrap();
        assert_eq!(region_radius(&quick), quick.inner_radius);
        let funnel = Config::embedded_default()
            .modified(|s| s.rig.factory.region_radius = Some(0.012))
            .unwrap();
        assert_eq!(region_radius(&build(&funnel, 1).unwrap()), 0.012);
        // The rule itself: narrowed by 2 bound while the centre keeps a disc of radius
        // bound; else the bore.
        assert_eq!(default_region_radius(0.0165, 0.002), 0.0125);
        assert_eq!(default_region_radius(0.012, 0.003), 0.006);
        assert_eq!(default_region_radius(0.0119, 0.003), 0.0119);
    }

    /// The three mass rules on the paper's seed (52.5 mg measured, 878 kg/m^3): extents
    /// keeps size and density (and so weighs 21 % less), measured_mass scales the size
    /// (the mass right, the volume 8 % per axis too large), measured_mass_density keeps the
    /// size and raises the density (the mass right at the same volume). Tolerance 1e-9:
    /// the rules are exact algebra on one voxel-integrated template.
    #[test]
    fn each_mass_rule_gives_the_mass_and_size_it_promises() {
        let ext = rig_with(ShapeMatch::Extents).template;
        let mm = rig_with(ShapeMatch::MeasuredMass).template;
        let md = rig_with(ShapeMatch::MeasuredMassDensity).template;
        let measured = 0.0525 / 1000.0;
        // extents: 41.6 mg at 878 kg/m^3 (issue 14), the clump two thirds of the shape.
        assert!((ext.clump_mass_kg - 41.6e-6).abs() < 0.5e-6, "{ext:?}");
        assert!((ext.mass_error - (ext.clump_mass_kg / measured - 1.0)).abs() < 1e-12);
        assert_eq!(ext.effective_density_kg_m3, 878.0);
        assert_eq!(ext.size_scale, 1.0);
        for t in [&mm, &md] {
            assert!(t.mass_error.abs() < 1e-9, "{t:?}");
            assert!((t.clump_mass_kg - measured).abs() < 1e-12);
        }
        assert!(mm.size_scale > 1.05 && mm.effective_density_kg_m3 == 878.0);
        assert!((mm.clump_volume_m3 / ext.clump_volume_m3 - mm.size_scale.powi(3)).abs() < 1e-9);
        assert_eq!(md.size_scale, 1.0);
        assert!((md.clump_volume_m3 - ext.clump_volume_m3).abs() < 1e-15);
        assert!((md.volume_error - ext.volume_error).abs() < 1e-12);
        let rho = 878.0 * measured / ext.clump_mass_kg;
        assert!((md.effective_density_kg_m3 - rho).abs() < 1e-9);
        assert!(
            (1090.0..1125.0).contains(&md.effective_density_kg_m3),
            "{rho}"
        );
    }

    /// The factory's clumps carry the effective density: a mean-size seed inserted by the
    /// mass-matched rig weighs the measured mass (sizes off: every seed is the mean one).
    #[test]
    fn mass_matched_seeds_inserted_by_the_factory_weigh_the_measured_mass() {
        let cfg = Config::embedded_default()
            .modified(|s| {
                s.effects.shape.match_ = ShapeMatch::MeasuredMassDensity;
                s.effects.size_distribution.enabled = false;
            })
            .unwrap();
        let mut rig = build(&cfg, 3).unwrap();
        while rig.world.bodies.is_empty() {
            rig.factory.update(&mut rig.world).unwrap();
            rig.world.step().unwrap();
        }
        let b = &rig.world.bodies[0];
        let mass = rig.world.templates[b.template as usize].mass;
        // The factory integrates its templates on a 32-voxel grid, the rig's mean one on
        // 48: they differ by the voxel integration error (2e-5 here), far below 1e-3.
        assert!((mass / 52.5e-6 - 1.0).abs() < 1e-3, "{mass}");
    }
}
