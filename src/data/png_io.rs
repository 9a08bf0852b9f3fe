//! PNG images: 8-bit RGB (and grey, RGBA, palette via expansion) for views, 16-bit grey
//! for KITTI disparities (value / 256, 0 = invalid).

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use autograd::ndarray::Array3;

use super::DataError;

/// A decoded PNG: `[channels, H, W]` samples scaled to their bit depth's maximum (8-bit:
/// 0..255, 16-bit: 0..65535) as f32, and that bit depth.
fn decode(path: &Path) -> Result<(Array3<f32>, u8), DataError> {
    let file = File::open(path).map_err(|e| DataError::io(path, e))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec.read_info().map_err(|e| DataError::format(path, format!("not a readable PNG: {e}")))?;
    let size = reader.output_buffer_size().ok_or_else(|| DataError::format(path, "PNG too large"))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(|e| DataError::format(path, format!("corrupt PNG data: {e}")))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = info.color_type.samples();
    let depth = info.bit_depth as u8;
    let mut out = Array3::<f32>::zeros((channels, h, w));
    for y in 0..h {
        let row = &buf[y * info.line_size..(y + 1) * info.line_size];
        for x in 0..w {
            for c in 0..channels {
                let i = x * channels + c;
                out[[c, y, x]] =
                    if depth == 16 { u16::from_be_bytes([row[2 * i], row[2 * i + 1]]) as f32 } else { row[i] as f32 };
            }
        }
    }
    Ok((out, depth))
}

/// Reads a view as `[3, H, W]` in [0, 1] (grey is repeated over the channels, alpha dropped).
pub fn read_rgb(path: &Path) -> Result<Array3<f32>, DataError> {
    let (img, depth) = decode(path)?;
    let max = if depth == 16 { 65535.0 } else { 255.0 };
    let (c, h, w) = img.dim();
    Ok(Array3::from_shape_fn((3, h, w), |(ch, y, x)| img[[if c >= 3 { ch } else { 0 }, y, x]] / max))
}

/// Reads a KITTI disparity: 16-bit grey, value / 256, 0 = invalid (kept 0).
pub fn read_disparity_u16(path: &Path) -> Result<autograd::ndarray::Array2<f32>, DataError> {
    let (img, depth) = decode(path)?;
    if depth != 16 || img.dim().0 != 1 {
        return Err(DataError::format(
            path,
            format!("a KITTI disparity is a 16-bit grey PNG, this is {depth}-bit with {} channels", img.dim().0),
        ));
    }
    Ok(img.index_axis(autograd::ndarray::Axis(0), 0).mapv(|v| v / 256.0))
}

/// Writes `[3, H, W]` (or `[1, H, W]`) values in [0, 1] as an 8-bit PNG.
pub fn write_rgb(path: &Path, img: &Array3<f32>) -> Result<(), DataError> {
    let (c, h, w) = img.dim();
    let color = match c {
        1 => png::ColorType::Grayscale,
        3 => png::ColorType::Rgb,
        _ => return Err(DataError::format(path, format!("cannot write {c} channels as PNG"))),
    };
    let mut data = Vec::with_capacity(c * h * w);
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                data.push((img[[ch, y, x]].clamp(0.0, 1.0) * 255.0).round() as u8);
            }
        }
    }
    write(path, w, h, color, png::BitDepth::Eight, &data)
}

/// Writes a disparity as a KITTI 16-bit PNG (`round(d * 256)`, invalid as 0).
pub fn write_disparity_u16(path: &Path, d: &autograd::ndarray::Array2<f32>) -> Result<(), DataError> {
    let (h, w) = d.dim();
    let mut data = Vec::with_capacity(2 * h * w);
    for v in d.iter() {
        let q = if v.is_finite() && *v > 0.0 { (v * 256.0).round().min(65535.0) as u16 } else { 0 };
        data.extend_from_slice(&q.to_be_bytes());
    }
    write(path, w, h, png::ColorType::Grayscale, png::BitDepth::Sixteen, &data)
}

fn write(
    path: &Path,
    w: usize,
    h: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), DataError> {
    let tmp = path.with_extension("png.tmp");
    let result = (|| -> Result<(), String> {
        let f = File::create(&tmp).map_err(|e| e.to_string())?;
        let mut enc = png::Encoder::new(BufWriter::new(f), w as u32, h as u32);
        enc.set_color(color);
        enc.set_depth(depth);
        let mut writer = enc.write_header().map_err(|e| e.to_string())?;
        writer.write_image_data(data).map_err(|e| e.to_string())?;
        writer.finish().map_err(|e| e.to_string())?;
        std::fs::rename(&tmp, path).map_err(|e| e.to_string())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(|m| DataError::format(path, m))
}
