//! The counting state of a meter run: which cells reach the release point with how many
//! seeds, where those seeds land on the belt, and the seeds crushed at a jam. Advanced at
//! every look, in the order of the module doc.

use super::{BEFORE_STRIKE_OFF_DEG, CRUSH_LOOKS, CRUSH_SPEED, CountedCell};
use crate::config::Meter;
use crate::scene::meter::{WheelFrame, cell_angle, cell_holding, nearest_cell};
use crate::state::World;

/// What a meter run has counted so far.
pub(super) struct Count<'a> {
    m: &'a Meter,
    frame: WheelFrame,
    /// The release point and the start of the fill zone, rad from the top.
    release: f64,
    entry: f64,
    /// Reach of a cell's pocket outward from its floor, m.
    reach: f64,
    /// The belt's height, m.
    belt: f64,
    /// Each cell's next count: the wheel angle at which its leading edge reaches the
    /// release point, rad.
    next_event: Vec<f64>,
    /// Each cell's next look before the strike-off: the wheel angle at which its middle
    /// comes [`BEFORE_STRIKE_OFF_DEG`] before the fill zone's end, rad; and the seeds in
    /// its pocket at its last such look (taken by its next count).
    next_before: Vec<f64>,
    before: Vec<Option<u32>>,
    /// The wheel angle at which counting began, rad.
    pub(super) count_from: Option<f64>,
    /// When the factory placed its last seed, s.
    pub(super) fill_end: Option<f64>,
    /// The counted cells.
    pub(super) cells: Vec<CountedCell>,
    /// Bodies of counted cells, on the belt or not yet.
    pub(super) tracked: Vec<usize>,
    /// Landings of tracked bodies (belt place, m).
    pub(super) landings: Vec<f64>,
    /// Per body: crossed the belt height.
    pub(super) crossed: Vec<bool>,
    /// Seeds that reached the belt from no counted cell.
    pub(super) uncounted: u32,
    /// Crushed seeds, parked apart, and where they were crushed (deg from the top).
    pub(super) parked: Vec<usize>,
    pub(super) crushed_at: Vec<f64>,
    /// Where each crushed seed's centre was against the wheel: (its height above the
    /// rim, m, negative inside a cell's pocket; its offset along the rim from the nearest
    /// cell's middle, m, positive ahead of it in the sense of rotation).
    pub(super) crushed_place: Vec<(f64, f64)>,
    /// Per body: looks in a row above the crush force.
    squeezed: Vec<u32>,
    /// When the last cell was counted, s.
    pub(super) last_count_t: f64,
}

impl<'a> Count<'a> {
    /// Nothing counted yet, the wheel turned `now_turned` rad; `max_thickness` is the
    /// largest seed thickness, m.
    pub(super) fn new(
        m: &'a Meter,
        frame: WheelFrame,
        now_turned: f64,
        max_thickness: f64,
    ) -> Self {
        let beta = m.cell_half_angle();
        let release = m.release_deg.to_radians();
        let tau = std::f64::consts::TAU;
        let next = |at: f64| -> Vec<f64> {
            (0..m.cells)
                .map(|k| {
                    let first = at - cell_angle(m, k);
                    first + tau * ((now_turned - first) / tau).ceil().max(0.0)
                })
                .collect()
        };
        let next_event = next(release - beta);
        let next_before = next((m.fill_zone_deg[1] - BEFORE_STRIKE_OFF_DEG).to_radians());
        Count {
            m,
            frame,
            release,
            entry: m.fill_zone_deg[0].to_radians(),
            reach: m.guard_clearance + max_thickness,
            belt: m.belt_height,
            next_event,
            before: vec![None; next_before.len()],
            next_before,
            count_from: None,
            fill_end: None,
            cells: Vec::new(),
            tracked: Vec::new(),
            landings: Vec::new(),
            crossed: Vec::new(),
            uncounted: 0,
            parked: Vec::new(),
            crushed_at: Vec::new(),
            crushed_place: Vec::new(),
            squeezed: Vec::new(),
            last_count_t: f64::INFINITY,
        }
    }

    /// The phase the run is in, in words.
    pub(super) fn phase(&self) -> &'static str {
        match (self.fill_end, self.count_from) {
            (None, _) => "filling the hopper",
            (Some(_), None) => "settling the hopper",
            _ => "counting",
        }
    }

    /// Every cell counted, and its seeds landed or given `wait` s since the last count.
    pub(super) fn done(&self, t: f64, wait: f64) -> bool {
        self.cells.len() as u32 >= self.m.cells_counted
            && (self.tracked.iter().all(|b| self.crossed[*b]) || t > self.last_count_t + wait)
    }

    /// Crushed seeds out (a squeeze that lasts: above the limit at [`CRUSH_LOOKS`] looks
    /// in a row, or at once when it already moves at [`CRUSH_SPEED`]; an impact's peak
    /// lasts a fraction of a millisecond): parked apart and at rest far from the meter,
    /// above the floor, at every look.
    pub(super) fn crush(&mut self, w: &mut World, turned: f64) {
        self.squeezed.resize(w.bodies.len(), 0);
        for (b, body) in w.bodies.iter().enumerate() {
            let pressed = w
                .force_scale
                .get(b)
                .is_some_and(|f| f64::from(*f) > self.m.crush_force);
            if pressed {
                self.squeezed[b] += 1;
            } else {
                self.squeezed[b] = 0;
            }
            let crushed =
                self.squeezed[b] >= CRUSH_LOOKS || (pressed && body.vel.length() > CRUSH_SPEED);
            if crushed && !self.parked.contains(&b) {
                self.parked.push(b);
                let (psi, rho, _) = self.frame.polar(body.pos.as_dvec3());
                self.crushed_at.push(psi.to_degrees());
                let (_, off) = nearest_cell(self.m, psi, turned);
                self.crushed_place
                    .push((rho - self.m.wheel_radius, rho * off.sin()));
            }
        }
        for (k, b) in self.parked.iter().enumerate() {
            let body = &mut w.bodies[*b];
            body.pos = glam::Vec3::new(1.0 + 0.02 * k as f32, 0.0, 0.5);
            body.vel = glam::Vec3::ZERO;
            body.w_body = glam::Vec3::ZERO;
        }
    }

    /// Counting begins `meter.settle_time` after the fill (the wheel turned `th` rad at
    /// time `t`); true when it began at this look.
    pub(super) fn start_counting(&mut self, t: f64, th: f64) -> bool {
        if self.count_from.is_none()
            && let Some(t0) = self.fill_end
            && t >= t0 + self.m.settle_time
        {
            self.count_from = Some(th);
            return true;
        }
        false
    }

    /// Cells whose leading edge reached the release point since the last look: counted
    /// (their seeds tracked) when that edge entered the fill zone after counting began.
    pub(super) fn count_cells(&mut self, w: &World, th: f64, t: f64) {
        let tau = std::f64::consts::TAU;
        for k in 0..self.next_before.len() {
            while th >= self.next_before[k] {
                self.next_before[k] += tau;
                let inside = w
                    .bodies
                    .iter()
                    .filter(|b| {
                        cell_holding(self.m, &self.frame, b.pos.as_dvec3(), th, 0.0)
                            == Some(k as u32)
                    })
                    .count();
                self.before[k] = Some(inside as u32);
            }
        }
        for k in 0..self.next_event.len() {
            while th >= self.next_event[k] {
                let entered = self.next_event[k] - (self.release - self.entry);
                self.next_event[k] += tau;
                if self.count_from.is_none_or(|c| entered < c)
                    || self.cells.len() as u32 >= self.m.cells_counted
                {
                    continue;
                }
                let mut n = 0;
                for (b, body) in w.bodies.iter().enumerate() {
                    if cell_holding(self.m, &self.frame, body.pos.as_dvec3(), th, self.reach)
                        == Some(k as u32)
                    {
                        n += 1;
                        if !self.tracked.contains(&b) {
                            self.tracked.push(b);
                        }
                    }
                }
                self.cells.push(CountedCell {
                    cell: k as u32,
                    time_s: t,
                    seeds: n,
                    // Its look on this turn (the fill zone's end lies between its entry,
                    // after counting began, and the release).
                    seeds_before_strike_off: self.before[k].take().unwrap_or(0),
                });
                self.last_count_t = t;
            }
        }
    }

    /// Seeds that crossed the belt height falling since the last look: a tracked seed's
    /// landing place (back to the moment it crossed, from its velocity; the planter moves
    /// along +side over the ground), an untracked one counted as uncounted.
    pub(super) fn land(&mut self, w: &World, t: f64) {
        if self.crossed.len() < w.bodies.len() {
            self.crossed.resize(w.bodies.len(), false);
        }
        for (b, body) in w.bodies.iter().enumerate() {
            if self.crossed[b] || body.pos.z >= self.belt as f32 || self.parked.contains(&b) {
                continue;
            }
            self.crossed[b] = true;
            if !self.tracked.contains(&b) {
                self.uncounted += 1;
                continue;
            }
            let vz = f64::from(body.vel.z).min(-1e-6);
            let dt_back = (self.belt - f64::from(body.pos.z)) / -vz;
            let p = body.pos.as_dvec3() - body.vel.as_dvec3() * dt_back;
            self.landings
                .push(p.dot(self.frame.side) + self.m.forward_speed * (t - dt_back));
        }
    }
}
