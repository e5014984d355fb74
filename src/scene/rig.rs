//! The paper's lifting-cylinder rig as a scene: aluminium plate (z = 0), open aluminium
//! cylinder standing on it, and a dynamic particle factory just above the cylinder.

use super::factory::{Factory, Region, SizeSampler};
use super::template::seed_template;
use crate::config::{Config, ShapeMatch};
use crate::cpu::dem::{Wall, World};
use crate::physics::contact::{LawOptions, PairParams, rayleigh_time};
use glam::Vec3;

/// A built rig.
pub struct Rig {
    /// The world, with plate and cylinder.
    pub world: World,
    /// The factory.
    pub factory: Factory,
    /// Index of the cylinder in `world.walls`.
    pub cylinder: usize,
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
    /// Largest sphere radius any seed of this rig can have, m (the templates of the
    /// extreme sizes; sizes the GPU grid cells).
    pub max_sphere_radius: f32,
}

/// Build the rig from a config with `seed` for every random choice.
pub fn build(cfg: &Config, seed: u64) -> Result<Rig, String> {
    let s = cfg.scene();
    let m = &s.materials;
    let rolling = s.effects.rolling_friction.enabled;
    let coh = &s.effects.cohesion;
    let pp = PairParams::new(&m.seed, &m.seed, &s.interactions.seed_seed, rolling)
        .with_cohesion(if coh.enabled { coh.energy_density } else { 0.0 });
    let pw = PairParams::new(
        &m.seed,
        &m.aluminium,
        &s.interactions.seed_aluminium,
        rolling,
    );
    let opt = LawOptions {
        rolling_radius: s.effects.rolling_friction.radius,
        clamp_attractive: s.contact.clamp_attractive_normal_force,
    };
    let n = s.effects.shape.spheres_per_seed;
    let p = &s.particles;
    let mean = seed_template(
        p.length.mean,
        p.width.mean,
        p.thickness.mean,
        n,
        m.seed.density,
        48,
    )
    .map_err(|e| e.to_string())?;
    let size_scale = match s.effects.shape.match_ {
        ShapeMatch::Extents => 1.0,
        ShapeMatch::MeasuredMass => (s.measured.thousand_seed_weight / 1000.0 / mean.mass).cbrt(),
    };
    // Time step from the smallest sphere any seed can have.
    let smallest = seed_template(
        p.length.min,
        p.width.min.min(p.length.min),
        p.thickness.min,
        n,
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
    let mut max_sphere_radius = 0.0f64;
    for l in [p.length.min, p.length.max] {
        for wd in [p.width.min, p.width.max] {
            for t in [p.thickness.min, p.thickness.max] {
                let mut d = [l, wd, t];
                d.sort_by(|a, b| b.total_cmp(a));
                let tpl = seed_template(d[0], d[1], d[2], n, m.seed.density, 16)
                    .map_err(|e| e.to_string())?;
                for e in &tpl.elements {
                    max_sphere_radius = max_sphere_radius.max(f64::from(e.radius));
                }
            }
        }
    }
    let max_sphere_radius = (max_sphere_radius * size_scale * 1.02) as f32;
    let dt = s.simulation.time_step_rayleigh_fraction
        * rayleigh_time(
            rmin,
            m.seed.density,
            m.seed.shear_modulus,
            m.seed.poisson_ratio,
        );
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
    let rig = &s.rig;
    let (ri, h) = (
        (rig.cylinder_inner_diameter / 2.0) as f32,
        rig.cylinder_height as f32,
    );
    world.walls.push(Wall::Cylinder {
        axis: [0.0, 0.0],
        z0: 0.0,
        height: h,
        inner_radius: ri,
        thickness: rig.cylinder_wall_thickness as f32,
        velocity: Vec3::new(0.0, 0.0, rig.lift_speed as f32),
        start_time: f32::INFINITY,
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
    // Factory: a cylindrical volume right above the rim, as in the paper ("the particle
    // factory was set up above the cylinder"), 40 % of the cylinder's height tall (at least
    // three seed lengths), so a fill that overflows spills over the rim.
    let region_h = (h * 0.4).max(3.0 * p.length.max as f32);
    let region = Region::Cylinder {
        axis: [0.0, 0.0],
        z0: h + 0.001,
        radius: ri,
        height: region_h,
    };
    let mut factory = Factory::new(
        region,
        rig.factory.rate,
        rig.factory.count,
        sizes,
        n,
        m.seed.density,
        seed,
    );
    factory.size_scale = size_scale;
    factory.velocity = Vec3::new(0.0, 0.0, -1.0);
    Ok(Rig {
        world,
        factory,
        cylinder: 1,
        inner_radius: ri,
        height: h,
        size_scale,
        mean_seed_mass: mean.mass * size_scale.powi(3),
        shape_match: s.effects.shape.match_,
        max_sphere_radius,
    })
}

impl Rig {
    /// Move the world out (for an engine to step), leaving an empty one with the same
    /// settings in its place.
    pub fn take_world(&mut self) -> World {
        let w = &self.world;
        let empty = World::new(w.gravity, w.dt, w.seed_seed, w.seed_wall, w.options);
        std::mem::replace(&mut self.world, empty)
    }
}
