//! Orthographic side-view silhouettes of a pile: every sphere of every clump projected
//! onto a vertical plane at a given azimuth, drawn dark on white at a stated resolution,
//! with the plate as a dark band below z = 0 (as in a photograph of the rig).

use glam::Vec3;
use image::{GrayImage, Luma};

/// Rendering options.
#[derive(Debug, Clone, Copy)]
pub struct RenderOptions {
    /// Resolution, pixels per mm.
    pub px_per_mm: f32,
    /// Margin around the pile, mm.
    pub margin_mm: f32,
    /// Thickness of the plate band drawn below z = 0, mm (0: none).
    pub plate_mm: f32,
}

impl Default for RenderOptions {
    /// 10 px/mm (a 40 mm pile is 400 px wide: the 0.1 mm pixel is 3 % of a seed's
    /// thickness), 5 mm margin, 2 mm plate band.
    fn default() -> Self {
        RenderOptions {
            px_per_mm: 10.0,
            margin_mm: 5.0,
            plate_mm: 2.0,
        }
    }
}

/// Render spheres (centre, radius in m) seen from azimuth `azimuth_rad` about the z axis
/// through `axis` (x, y in m). The horizontal image axis is (cos a, sin a, 0).
pub fn render(
    spheres: &[(Vec3, f32)],
    axis: [f32; 2],
    azimuth_rad: f32,
    opt: &RenderOptions,
) -> GrayImage {
    let eu = Vec3::new(azimuth_rad.cos(), azimuth_rad.sin(), 0.0);
    let s = opt.px_per_mm * 1000.0; // px per m
    let proj: Vec<(f32, f32, f32)> = spheres
        .iter()
        .map(|(c, r)| ((*c - Vec3::new(axis[0], axis[1], 0.0)).dot(eu), c.z, *r))
        .collect();
    let umax = proj
        .iter()
        .map(|(u, _, r)| u.abs() + r)
        .fold(0.001f32, f32::max);
    let ztop = proj.iter().map(|(_, z, r)| z + r).fold(0.001f32, f32::max);
    let m = opt.margin_mm / 1000.0;
    let width = ((2.0 * (umax + m)) * s).ceil() as u32;
    let plate = opt.plate_mm / 1000.0;
    let height = ((ztop + m + plate + m) * s).ceil() as u32;
    let mut img = GrayImage::from_pixel(width.max(1), height.max(1), Luma([255]));
    let to_px = |u: f32, z: f32| ((u + umax + m) * s, (ztop + m - z) * s);
    for &(u, z, r) in &proj {
        let (cx, cy) = to_px(u, z);
        let rp = r * s;
        let (x0, x1) = (
            (cx - rp).floor().max(0.0) as u32,
            ((cx + rp).ceil() as u32).min(width - 1),
        );
        let (y0, y1) = (
            (cy - rp).floor().max(0.0) as u32,
            ((cy + rp).ceil() as u32).min(height - 1),
        );
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                if dx * dx + dy * dy <= rp * rp {
                    img.put_pixel(x, y, Luma([40]));
                }
            }
        }
    }
    if plate > 0.0 {
        let (_, y_top) = to_px(0.0, 0.0);
        let y_bot = y_top + plate * s;
        for y in (y_top.max(0.0) as u32)..(y_bot.ceil() as u32).min(height) {
            for x in 0..width {
                img.put_pixel(x, y, Luma([90]));
            }
        }
    }
    img
}
