//! `gpudem measure`: the repose angle of a picture (a photograph or a rendered pile).

use super::*;

/// Parse a height window "low:high".
pub fn parse_window(s: &str) -> Result<(f64, f64), CmdError> {
    let bad = || {
        CmdError::BadInput(format!(
            "--window {s:?}: expected low:high with 0 <= low < high <= 1, e.g. 0.2:0.8"
        ))
    };
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(0.0..1.0).contains(&a) || b <= a || b > 1.0 {
        return Err(bad());
    }
    Ok((a, b))
}

/// Read a picture (PNG or JPEG) within the size limits: the file's bytes, then its
/// pixel count from the header, before anything is decoded.
pub fn read_picture(path: &Path) -> Result<::image::DynamicImage, CmdError> {
    let bytes = crate::util::read_bounded(path, crate::util::limits::IMAGE_BYTES, "picture")
        .map_err(|e| CmdError::BadInput(e.to_string()))?;
    decode_picture(&bytes, &path.display().to_string())
}

/// Decode a picture's bytes (PNG or JPEG, told apart by their content), refusing one of
/// more than [`crate::measure::repose::MAX_PIXELS`] pixels from its header before it is
/// decoded. `name` names it in messages.
pub fn decode_picture(bytes: &[u8], name: &str) -> Result<::image::DynamicImage, CmdError> {
    use crate::measure::repose::MAX_PIXELS;
    let cannot = |e: &dyn std::fmt::Display| {
        CmdError::BadInput(format!("cannot read the picture {name} (PNG or JPEG): {e}"))
    };
    let reader = || {
        ::image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| cannot(&e))
    };
    let (w, h) = reader()?.into_dimensions().map_err(|e| cannot(&e))?;
    if u64::from(w) * u64::from(h) > MAX_PIXELS {
        return Err(CmdError::BadInput(format!(
            "{name}: {w} x {h} pixels; a picture may have at most {MAX_PIXELS} pixels (downscale it)"
        )));
    }
    reader()?.decode().map_err(|e| cannot(&e))
}

/// `gpudem measure <image>`: the repose angle of a pile in a picture.
pub fn measure(
    image: &Path,
    light_pile: bool,
    window: &str,
    overlay: Option<&Path>,
    json: bool,
) -> CmdResult {
    use crate::measure::repose::{MeasureError, MeasureOptions};
    let (lo, hi) = parse_window(window)?;
    let overlay_format = match overlay {
        Some(p) => {
            let format = match p
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase)
                .as_deref()
            {
                Some("png") => ::image::ImageFormat::Png,
                Some("jpg" | "jpeg") => ::image::ImageFormat::Jpeg,
                _ => {
                    return Err(CmdError::BadInput(format!(
                        "--overlay {}: the name must end in .png, .jpg or .jpeg (the format written)",
                        p.display()
                    )));
                }
            };
            crate::util::ensure_writable_file(p, "--overlay").map_err(CmdError::BadInput)?;
            Some(format)
        }
        None => None,
    };
    let img = read_picture(image)?;
    let opt = MeasureOptions {
        window_low: lo,
        window_high: hi,
        dark_pile: !light_pile,
        ..MeasureOptions::default()
    };
    let (m, ov) =
        crate::measure::repose::measure(&img, &opt, overlay.is_some()).map_err(|e| match e {
            MeasureError::Options(m) => CmdError::BadInput(m),
            // A picture with no measurable pile is input that cannot be used (exit 2).
            other => CmdError::BadInput(format!("{}: {other}", image.display())),
        })?;
    if let (Some(p), Some(ov), Some(format)) = (overlay, ov, overlay_format) {
        let rgba = ::image::DynamicImage::ImageRgb8(ov).to_rgba8();
        crate::doe::charts::write_image_atomically(&rgba, p, format)
            .map_err(|e| CmdError::Other(anyhow::anyhow!("{e}")))?;
    }
    if json {
        return print_json(&m);
    }
    println!(
        "{}: repose angle {:.2} deg (left {:.2}, right {:.2}); Otsu level {:.3}; fit window {:.0}-{:.0} % of the pile height; {} + {} edge points; {} plate rows removed, {} stray components ignored",
        image.display(),
        m.angle_deg,
        m.left_deg,
        m.right_deg,
        m.threshold,
        lo * 100.0,
        hi * 100.0,
        m.left.points,
        m.right.points,
        m.plate_rows,
        m.dropped_components
    );
    Ok(())
}
