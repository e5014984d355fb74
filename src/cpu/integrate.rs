//! CPU mirror of the stage `dem_integrate` (shaders/dem_integrate.wgsl): for each clump of
//! one world, the reduction of its spheres' loads in sphere order, gravity, the
//! integration (translation semi-implicit Euler, rotation [`rotate_rk4`]), the placement
//! of its spheres and the skin test that asks the world for a neighbour-list rebuild.
//! The same arithmetic as the CPU reference's step (`World::step`), from per-sphere loads.

use super::dem::rotate_rk4;
use crate::state::World;
use glam::Vec3;

/// What `dem_integrate` writes for one world.
#[derive(Debug, Clone, PartialEq)]
pub struct Integrated {
    /// Per sphere: new centre (m) and velocity (m/s).
    pub spheres: Vec<(Vec3, Vec3)>,
    /// Some sphere moved more than half the skin from its position at the last rebuild.
    pub rebuild: bool,
}

/// Mirror of `dem_integrate`: advance `world`'s bodies by one step of `world.dt` under the
/// per-sphere `loads` (force N, torque about the clump's centre N m; sphere order) plus
/// gravity, and place the spheres. `ref_pos`: each sphere's centre at the last rebuild (m);
/// `skin`: the Verlet skin (m).
pub fn dem_integrate(
    world: &mut World,
    loads: &[(Vec3, Vec3)],
    ref_pos: &[Vec3],
    skin: f32,
) -> Integrated {
    let dt = world.dt;
    let mut spheres = Vec::with_capacity(loads.len());
    let mut rebuild = false;
    let half = skin * 0.5;
    for b in &mut world.bodies {
        let elements = &world.templates[b.template as usize].elements;
        let s0 = b.first_sphere as usize;
        let (mut f, mut tq) = (Vec3::ZERO, Vec3::ZERO);
        for (force, torque) in &loads[s0..s0 + elements.len()] {
            f += *force;
            tq += *torque;
        }
        f += world.gravity * b.mass;
        b.vel += f / b.mass * dt;
        b.pos += b.vel * dt;
        (b.q, b.w_body) = rotate_rk4(b.q, b.w_body, b.inertia, tq, dt);
        let w_world = b.w_world();
        for (k, e) in elements.iter().enumerate() {
            let p = b.pos + b.q * Vec3::from_array(e.offset);
            spheres.push((p, b.vel + w_world.cross(p - b.pos)));
            if (p - ref_pos[s0 + k]).length_squared() > half * half {
                rebuild = true;
            }
        }
    }
    world.time += f64::from(dt);
    world.steps += 1;
    Integrated { spheres, rebuild }
}
