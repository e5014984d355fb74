//! The repose-angle image pipeline on synthetic piles of known angle: clean, noisy, with an
//! uneven background, a plate edge, stray seeds, and a light pile on a dark background.
//! Tolerance 0.5 deg (the issue's): the edge is quantised to whole pixels, which the line
//! fit over ~200 rows averages well below that.

use gpudem::measure::repose::{MeasureOptions, measure};
use image::{DynamicImage, GrayImage, Luma};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};

#[derive(Clone, Copy, Default)]
struct Spoil {
    noise: f64,
    gradient: bool,
    plate: bool,
    strays: bool,
    light_pile: bool,
}

/// A cone of `angle` degrees: base 500 px wide (at most 300 px high), on a 700 x 420 picture.
fn pile(angle: f64, s: Spoil, seed: u64) -> DynamicImage {
    let (w, h) = (700u32, 420u32);
    let base_y = 360.0;
    let half = 250.0f64.min(300.0 / angle.to_radians().tan());
    let top = half * angle.to_radians().tan();
    let cx = 350.0;
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    let noise = Normal::new(0.0, s.noise.max(1e-9)).unwrap();
    let strays: Vec<(f64, f64)> = if s.strays {
        vec![
            (40.0, base_y - 8.0),
            (660.0, base_y - 8.0),
            (75.0, base_y - 6.0),
        ]
    } else {
        vec![]
    };
    let img = GrayImage::from_fn(w, h, |x, y| {
        let (xf, yf) = (x as f64 + 0.5, y as f64 + 0.5);
        let height = base_y - yf;
        let in_pile = height >= 0.0 && height <= top - (xf - cx).abs() * angle.to_radians().tan();
        let in_plate = s.plate && yf >= base_y && yf < base_y + 25.0;
        let in_stray = strays
            .iter()
            .any(|(sx, sy)| (xf - sx).powi(2) + (yf - sy).powi(2) <= 36.0);
        let (fg, bg) = if s.light_pile {
            (210.0, 50.0)
        } else {
            (40.0, 230.0)
        };
        let mut v = if in_pile || in_stray || in_plate {
            fg
        } else {
            bg
        };
        if s.gradient {
            v += if s.light_pile { 40.0 } else { -60.0 } * xf / f64::from(w)
                + 20.0 * yf / f64::from(h);
        }
        if s.noise > 0.0 {
            v += noise.sample(&mut rng);
            if rng.random::<f64>() < 0.002 {
                v = if rng.random::<bool>() { 0.0 } else { 255.0 };
            }
        }
        Luma([v.round().clamp(0.0, 255.0) as u8])
    });
    DynamicImage::ImageLuma8(img)
}

fn check(angle: f64, s: Spoil, label: &str) {
    let opt = MeasureOptions {
        dark_pile: !s.light_pile,
        ..MeasureOptions::default()
    };
    let (m, _) = measure(&pile(angle, s, angle as u64), &opt, false)
        .unwrap_or_else(|e| panic!("{label} {angle}: {e}"));
    eprintln!(
        "{label} {angle}: left {:.3} right {:.3} mean {:.3}",
        m.left_deg, m.right_deg, m.angle_deg
    );
    for (side, v) in [
        ("left", m.left_deg),
        ("right", m.right_deg),
        ("mean", m.angle_deg),
    ] {
        assert!(
            (v - angle).abs() <= 0.5,
            "{label} {angle} deg: {side} reads {v:.3}"
        );
    }
}

const ANGLES: [f64; 4] = [25.0, 30.0, 38.52, 45.0];

#[test]
fn clean_cones_read_their_angle() {
    for a in ANGLES {
        check(a, Spoil::default(), "clean");
    }
}

#[test]
fn noisy_cones_on_an_uneven_background_read_their_angle() {
    for a in ANGLES {
        check(
            a,
            Spoil {
                noise: 15.0,
                gradient: true,
                ..Default::default()
            },
            "noisy+gradient",
        );
    }
}

#[test]
fn plate_edge_and_stray_seeds_do_not_bend_the_fit() {
    for a in ANGLES {
        check(
            a,
            Spoil {
                plate: true,
                strays: true,
                noise: 8.0,
                ..Default::default()
            },
            "plate+strays",
        );
    }
}

#[test]
fn light_pile_on_dark_background_with_option() {
    for a in ANGLES {
        check(
            a,
            Spoil {
                light_pile: true,
                noise: 10.0,
                gradient: true,
                ..Default::default()
            },
            "light pile",
        );
    }
}

#[test]
fn a_picture_without_a_pile_is_refused_clearly() {
    let blank = DynamicImage::ImageLuma8(GrayImage::from_pixel(300, 200, Luma([200])));
    let e = measure(&blank, &MeasureOptions::default(), false)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("no pile found"), "{e}");
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(9);
    let speckle = DynamicImage::ImageLuma8(GrayImage::from_fn(300, 200, |_, _| {
        Luma([if rng.random::<f64>() < 0.5 { 30 } else { 220 }])
    }));
    let e = measure(&speckle, &MeasureOptions::default(), false)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("no pile found"), "{e}");
}

#[test]
fn rendered_sphere_cone_reads_near_its_angle() {
    use gpudem::measure::silhouette::{RenderOptions, render};
    // Spheres of 1.5 mm filling a 35 deg cone of 30 mm base radius, on the plate.
    let (r, angle) = (0.0015f32, 35f32);
    let mut spheres = Vec::new();
    let rb = 0.03f32;
    let mut z = r;
    while z < rb * angle.to_radians().tan() {
        let rho = rb - z / angle.to_radians().tan() - r;
        let mut x = -rho;
        while x <= rho {
            let yr = (rho * rho - x * x).max(0.0).sqrt();
            let mut y = -yr;
            while y <= yr {
                spheres.push((glam::Vec3::new(x, y, z), r));
                y += 1.5 * r;
            }
            x += 1.5 * r;
        }
        z += 1.5 * r;
    }
    for az in [0.0f32, 0.7, 1.9] {
        let img = render(&spheres, [0.0, 0.0], az, &RenderOptions::default());
        let (m, _) = measure(
            &DynamicImage::ImageLuma8(img),
            &MeasureOptions::default(),
            false,
        )
        .unwrap();
        eprintln!(
            "rendered cone az {az}: {:.2} (left {:.2}, right {:.2})",
            m.angle_deg, m.left_deg, m.right_deg
        );
        // Tolerance 1.5 deg: sphere bumps of 1.5 mm on a 21 mm high flank.
        assert!(
            (m.angle_deg - f64::from(angle)).abs() < 1.5,
            "az {az}: {:.2}",
            m.angle_deg
        );
        assert!(
            m.plate_rows > 0,
            "the plate band must be recognised and removed"
        );
    }
}

#[test]
fn measure_command_reads_a_png_prints_json_and_writes_the_overlay() {
    let dir = std::env::temp_dir().join(format!("gpudem-measure-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("pile.png");
    pile(
        38.52,
        Spoil {
            noise: 10.0,
            plate: true,
            ..Default::default()
        },
        3,
    )
    .save(&png)
    .unwrap();
    let overlay = dir.join("overlay.png");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args([
            "measure",
            png.to_str().unwrap(),
            "--json",
            "--overlay",
            overlay.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in ["angle_deg", "left_deg", "right_deg"] {
        assert!(
            (v[k].as_f64().unwrap() - 38.52).abs() <= 0.5,
            "{k} = {}",
            v[k]
        );
    }
    assert!(image::open(&overlay).is_ok());
    let blank = dir.join("blank.png");
    GrayImage::from_pixel(200, 100, Luma([250]))
        .save(&blank)
        .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(["measure", blank.to_str().unwrap()])
        .output()
        .unwrap();
    // A picture with nothing to measure is input that cannot be used: exit 2 (issue 18).
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no pile found"));
}

fn gpudem(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(args)
        .output()
        .unwrap()
}

/// `--help` promises JPEG: a JPEG photograph is read, and an overlay is written in the
/// format its name says (JPEG bytes in a .jpg, PNG bytes in a .png); any other name is
/// refused before the measurement.
#[test]
fn jpeg_pictures_are_read_and_overlays_are_written_in_the_named_format() {
    let dir = std::env::temp_dir().join(format!("gpudem-measure-jpeg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let jpg = dir.join("pile.jpg");
    pile(38.52, Spoil::default(), 4)
        .to_rgb8()
        .save_with_format(&jpg, image::ImageFormat::Jpeg)
        .unwrap();
    for (name, magic) in [
        ("ov.jpg", &[0xFFu8, 0xD8, 0xFF][..]),
        ("ov.PNG", b"\x89PNG"),
    ] {
        let ov = dir.join(name);
        let out = gpudem(&[
            "measure",
            jpg.to_str().unwrap(),
            "--json",
            "--overlay",
            ov.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        // JPEG's 8x8 blocks blur the edge by a pixel or two; the fit over ~200 rows keeps
        // the angle within the same 0.5 deg as a PNG.
        let a = v["angle_deg"].as_f64().unwrap();
        assert!((a - 38.52).abs() <= 0.5, "JPEG angle {a}");
        let bytes = std::fs::read(&ov).unwrap();
        assert!(bytes.starts_with(magic), "{name}: {:?}", &bytes[..4]);
    }
    let out = gpudem(&[
        "measure",
        jpg.to_str().unwrap(),
        "--overlay",
        dir.join("ov.gif").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("must end in .png, .jpg or .jpeg"), "{e}");
    assert!(!dir.join("ov.gif").exists());
}

/// A pile cut out onto a transparent background (transparent pixels whose colour is
/// black, as many editors store them) measures like the same pile on white.
#[test]
fn transparency_is_read_as_background() {
    let opaque = pile(35.0, Spoil::default(), 5).to_luma8();
    let cut_out = image::RgbaImage::from_fn(opaque.width(), opaque.height(), |x, y| {
        let v = opaque.get_pixel(x, y).0[0];
        if v < 128 {
            image::Rgba([v, v, v, 255])
        } else {
            image::Rgba([0, 0, 0, 0])
        }
    });
    let (m, _) = measure(
        &DynamicImage::ImageRgba8(cut_out),
        &MeasureOptions::default(),
        false,
    )
    .expect("the cut-out pile measures");
    assert!((m.angle_deg - 35.0).abs() <= 0.5, "{}", m.angle_deg);
}

/// CRC-32 (IEEE) for a hand-made PNG header.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for b in bytes {
        c ^= u32::from(*b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A 20000 x 20000 picture (4e8 pixels, ~10 GB in the pipeline) is refused from its header,
/// before anything is decoded; the file here is only its header chunks (34 + 24 bytes).
#[test]
fn an_oversized_picture_is_refused_from_its_header() {
    let dir = std::env::temp_dir().join(format!("gpudem-measure-big-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(20_000u32.to_be_bytes());
    ihdr.extend(20_000u32.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]); // 8-bit greyscale, deflate, no filter, no interlace
    png.extend(13u32.to_be_bytes());
    png.extend(&ihdr);
    png.extend(crc32(&ihdr).to_be_bytes());
    // The decoder reads the header chunks up to the first image data: an empty IDAT and
    // the end chunk.
    for name in [&b"IDAT"[..], b"IEND"] {
        png.extend(0u32.to_be_bytes());
        png.extend(name);
        png.extend(crc32(name).to_be_bytes());
    }
    let path = dir.join("huge.png");
    std::fs::write(&path, &png).unwrap();
    let out = gpudem(&["measure", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("20000 x 20000 pixels; a picture may have at most 40000000 pixels"),
        "{e}"
    );
}

/// Spheres of radius `r` centred on the surface of a cone of `angle` deg and base radius
/// `rb` whose axis is at `axis` (m), on a grid of `r` / 2 jittered by up to r / 4 (seeded):
/// their envelope is the cone raised by r / cos(angle), a cone of the same angle.
fn sphere_cone(angle: f32, rb: f32, r: f32, axis: [f32; 2], seed: u64) -> Vec<(glam::Vec3, f32)> {
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    let t = angle.to_radians().tan();
    let step = r / 2.0;
    let n = (rb / step) as i32;
    let mut spheres = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            let x = i as f32 * step + (rng.random::<f32>() - 0.5) * step / 2.0;
            let y = j as f32 * step + (rng.random::<f32>() - 0.5) * step / 2.0;
            let rho = (x * x + y * y).sqrt();
            if rho <= rb {
                spheres.push((glam::Vec3::new(x + axis[0], y + axis[1], (rb - rho) * t), r));
            }
        }
    }
    spheres
}

#[test]
fn a_cone_fitted_to_the_whole_surface_reads_the_angle_of_a_sphere_cone_off_the_axis() {
    use gpudem::measure::bed::{ViewSettings, mean_sd, measure_views};
    use gpudem::measure::cone::fit_cone;
    // Cones of 30, 38.5 and 45 deg whose apex is 6 mm off the cylinder's axis in x and
    // -4 mm in y, plus a seed lying apart (it must not join the pile); three jitters each.
    for (k, angle) in [30.0f32, 38.5, 45.0].into_iter().enumerate() {
        for seed in 1..=3u64 {
            let mut spheres =
                sphere_cone(angle, 0.03, 0.0015, [0.006, -0.004], seed + 10 * k as u64);
            spheres.push((glam::Vec3::new(0.08, 0.0, 0.0015), 0.0015));
            let c = fit_cone(&spheres, 0.2, 0.8).expect("a cone");
            let settings = ViewSettings {
                views: 4,
                px_per_mm: 10.0,
                window_low: 0.2,
                window_high: 0.8,
            };
            let (views, _) = mean_sd(&measure_views(&spheres, &settings, None).unwrap());
            eprintln!(
                "cone {angle} seed {seed}: fitted {:.2} deg, axis ({:.2}, {:.2}) mm, {} cells, rms {:.3} mm; 4 views {views:.2}",
                c.angle_deg,
                c.axis_m[0] * 1e3,
                c.axis_m[1] * 1e3,
                c.cells,
                c.rms_m * 1e3
            );
            // 0.5 deg: the envelope of spheres jittered by r / 4 is bumpy by about 0.05 mm
            // on a 17-30 mm high flank; the height map's cells are 0.25 mm.
            assert!(
                (c.angle_deg - f64::from(angle)).abs() < 0.5,
                "{angle}: {:.2}",
                c.angle_deg
            );
            // The views of the same cone read the same angle (the 2D definition).
            assert!(
                (views - f64::from(angle)).abs() < 0.5,
                "{angle}: views {views:.2}"
            );
            // The apex axis found within 0.5 mm of the cone's.
            assert!(
                (c.axis_m[0] - 0.006).abs() < 5e-4 && (c.axis_m[1] + 0.004).abs() < 5e-4,
                "axis {:?}",
                c.axis_m
            );
        }
    }
    // No pile, or no window.
    assert!(fit_cone(&[], 0.2, 0.8).is_none());
    let cone = sphere_cone(38.5, 0.03, 0.0015, [0.0, 0.0], 1);
    assert!(fit_cone(&cone, 0.8, 0.2).is_none(), "an inverted window");
}
