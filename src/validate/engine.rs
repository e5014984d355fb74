//! The engines a case steps its world on, and the floors it rests on.

use super::*;

/// The engine a case steps its world on: the CPU reference, or the WGSL pipeline on a GPU
/// adapter (the mesh cases run on both).
#[derive(Clone, Copy)]
pub enum Engine<'a> {
    /// The CPU reference.
    Cpu,
    /// The GPU pipeline on this adapter.
    Gpu(
        &'a crate::gpu::GpuContext,
        &'a crate::gpu::dem::DemPipelines,
    ),
}

/// A case's world on its engine.
pub(super) enum Stepper<'a> {
    Cpu(Box<World>),
    Gpu(Box<crate::gpu::dem::DemBatch<'a>>),
}

impl<'a> Stepper<'a> {
    pub(super) fn new(engine: Engine<'a>, w: World) -> Stepper<'a> {
        match engine {
            Engine::Cpu => Stepper::Cpu(Box::new(w)),
            Engine::Gpu(ctx, pipes) => {
                let max_r = crate::gpu::dem::max_radius(&w);
                let cap = crate::gpu::dem::Capacity {
                    clumps: w.bodies.len(),
                    spheres: w.sphere_count(),
                };
                let skin = crate::run::SKIN_FRACTION * max_r;
                Stepper::Gpu(Box::new(
                    crate::gpu::dem::DemBatch::new(ctx, pipes, vec![w], &[cap], max_r, skin)
                        .expect("a one-world GPU batch"),
                ))
            }
        }
    }

    pub(super) fn world(&mut self) -> &mut World {
        match self {
            Stepper::Cpu(w) => w,
            Stepper::Gpu(b) => &mut b.worlds[0],
        }
    }

    /// Advance `n` steps.
    pub(super) fn steps(&mut self, n: u32) {
        match self {
            Stepper::Cpu(w) => {
                for _ in 0..n {
                    w.step().expect("stable");
                }
            }
            Stepper::Gpu(b) => b.advance(n).expect("stable"),
        }
    }

    /// Step until the world's time reaches `t`, s (the CPU reference one step at a time,
    /// the GPU in chunks of up to 100 steps that stop on the first step at or past `t`).
    pub(super) fn run_until(&mut self, t: f64) {
        while self.world().time < t {
            let n = match self {
                Stepper::Cpu(_) => 1,
                Stepper::Gpu(b) => {
                    let w = &b.worlds[0];
                    (((t - w.time) / f64::from(w.dt)).floor() as u32).clamp(1, 100)
                }
            };
            self.steps(n);
        }
    }

    /// Contacts in the last step.
    pub(super) fn contacts(&mut self) -> usize {
        match self {
            Stepper::Cpu(w) => w.contacts,
            Stepper::Gpu(b) => b.read_loads(0).contacts,
        }
    }
}

/// What the plate cases stand on: the analytic plane z = 0, or a mesh (`validate::mesh`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Floor {
    /// `Wall::Plane` z = 0.
    Plane,
    /// A triangulated plate in z = 0 ([`mesh::plate`]).
    MeshPlate,
    /// A triangulated cube below z = 0 and y = 0 (and x = 0), for edge and corner impacts.
    MeshBox,
    /// [`Floor::MeshPlate`] of a material of its own: the world's seed-wall pair but the
    /// static friction `mu_s` (restitution 0.2, no rolling friction).
    MeshPlateOf {
        /// Its static friction coefficient.
        mu_s: f64,
    },
    /// [`Floor::MeshPlate`] that yields: a compliant wall whose elastic force stops at
    /// `yield_force` (N; `MeshWall::yield_force`).
    MeshPlateYielding {
        /// Its yield force, N.
        yield_force: f32,
    },
}

impl Floor {
    pub(super) fn install(self, w: &mut World) {
        match self {
            Floor::Plane => w.walls.push(Wall::Plane {
                point: Vec3::ZERO,
                normal: Vec3::Z,
            }),
            Floor::MeshPlate => w.meshes.push(crate::state::MeshWall::new(
                "plate",
                mesh::plate(),
                crate::state::MeshMotion::Fixed,
                0.01,
            )),
            Floor::MeshBox => w.meshes.push(crate::state::MeshWall::new(
                "box",
                mesh::cube_below_origin(),
                crate::state::MeshMotion::Fixed,
                0.01,
            )),
            Floor::MeshPlateOf { mu_s } => {
                let m = mats();
                let mut plate = crate::state::MeshWall::new(
                    "plate",
                    mesh::plate(),
                    crate::state::MeshMotion::Fixed,
                    0.01,
                );
                plate.pair = Some(pair(&m.seed, &m.al, 0.2, mu_s, 0.0));
                w.meshes.push(plate);
            }
            Floor::MeshPlateYielding { yield_force } => {
                let mut plate = crate::state::MeshWall::new(
                    "plate",
                    mesh::plate(),
                    crate::state::MeshMotion::Fixed,
                    0.01,
                );
                plate.yield_force = yield_force;
                w.meshes.push(plate);
            }
        }
    }
}
