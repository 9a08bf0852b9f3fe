//! Images through the `image` crate: views in PNG (8/16-bit; grey, RGB, RGBA, palette),
//! JPEG, WebP and BMP; KITTI disparities as 16-bit grey PNG (value / 256, 0 = invalid);
//! and the PNGs the tools write (views, colour maps, KITTI disparities).
//!
//! Every decode runs under a pixel limit ([`MAX_PIXELS`]), checked on the header before
//! the decoder allocates, so a corrupted or hostile header is an error naming the file,
//! never an allocation of its claimed size.

use std::io::Cursor;
use std::path::Path;

use autograd::ndarray::{Array2, Array3};
use image::{DynamicImage, ImageFormat, ImageReader, Limits};

use super::DataError;

/// The most pixels a decoded image may have (8192 x 8192).
pub const MAX_PIXELS: u64 = 1 << 26;
/// The decoder's allocation limit: the largest image at 16-bit RGBA.
const MAX_ALLOC: u64 = MAX_PIXELS * 8;

/// Opens `path` with its format guessed from the content (not the extension).
fn reader(path: &Path) -> Result<ImageReader<std::io::BufReader<std::fs::File>>, DataError> {
    ImageReader::open(path)
        .map_err(|e| DataError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| DataError::io(path, e))
}

/// Decodes `path` under the pixel limit.
fn decode(path: &Path) -> Result<DynamicImage, DataError> {
    let unreadable = |e: image::ImageError| DataError::format(path, format!("not a readable image: {e}"));
    let (w, h) = reader(path)?.into_dimensions().map_err(unreadable)?;
    let pixels = u64::from(w) * u64::from(h);
    if pixels > MAX_PIXELS || pixels == 0 {
        return Err(DataError::format(
            path,
            format!("the header says {w}x{h} pixels; the limit is 1 to {MAX_PIXELS} (8192x8192)"),
        ));
    }
    let mut r = reader(path)?;
    let mut limits = Limits::default();
    limits.max_image_width = Some(w);
    limits.max_image_height = Some(h);
    limits.max_alloc = Some(MAX_ALLOC);
    r.limits(limits);
    r.decode().map_err(unreadable)
}

/// Reads a view as `[3, H, W]` in [0, 1]: grey is replicated over the channels, alpha
/// dropped, 8-bit samples divided by 255 and 16-bit ones by 65535.
pub fn read_rgb(path: &Path) -> Result<Array3<f32>, DataError> {
    let img = decode(path)?.into_rgb32f();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.into_raw();
    Ok(Array3::from_shape_fn((3, h, w), |(c, y, x)| raw[(y * w + x) * 3 + c]))
}

/// Reads a KITTI disparity: 16-bit grey PNG, value / 256, 0 = invalid (kept 0).
pub fn read_disparity_u16(path: &Path) -> Result<Array2<f32>, DataError> {
    match decode(path)? {
        DynamicImage::ImageLuma16(img) => {
            let (w, h) = (img.width() as usize, img.height() as usize);
            let raw = img.into_raw();
            Ok(Array2::from_shape_fn((h, w), |(y, x)| raw[y * w + x] as f32 / 256.0))
        }
        other => Err(DataError::format(
            path,
            format!("a KITTI disparity is a 16-bit grey PNG, this one is {:?}", other.color()),
        )),
    }
}

/// Encodes `img` as PNG and writes it atomically.
fn write_png(path: &Path, img: DynamicImage) -> Result<(), DataError> {
    let mut bytes = Vec::new();
    img.write_to(&mut Cursor::new(&mut bytes), ImageFormat::Png)
        .map_err(|e| DataError::format(path, format!("PNG encoding: {e}")))?;
    autograd::io::write_atomic(path, &bytes).map_err(|e| DataError::format(path, e.to_string()))
}

/// Writes `[3, H, W]` (or `[1, H, W]`) values in [0, 1] as an 8-bit PNG.
pub fn write_rgb(path: &Path, img: &Array3<f32>) -> Result<(), DataError> {
    let (c, h, w) = img.dim();
    let mut data = Vec::with_capacity(c * h * w);
    for y in 0..h {
        for x in 0..w {
            for ch in 0..c {
                data.push((img[[ch, y, x]].clamp(0.0, 1.0) * 255.0).round() as u8);
            }
        }
    }
    let (w32, h32) = (w as u32, h as u32);
    let dynamic = match c {
        1 => image::GrayImage::from_raw(w32, h32, data).map(DynamicImage::ImageLuma8),
        3 => image::RgbImage::from_raw(w32, h32, data).map(DynamicImage::ImageRgb8),
        _ => return Err(DataError::format(path, format!("cannot write {c} channels as PNG"))),
    };
    write_png(path, dynamic.expect("buffer sized to the image"))
}

/// Writes a disparity as a KITTI 16-bit PNG (`round(d * 256)`, invalid as 0).
pub fn write_disparity_u16(path: &Path, d: &Array2<f32>) -> Result<(), DataError> {
    let (h, w) = d.dim();
    let data: Vec<u16> =
        d.iter().map(|v| if v.is_finite() && *v > 0.0 { (v * 256.0).round().min(65535.0) as u16 } else { 0 }).collect();
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w as u32, h as u32, data).expect("sized");
    write_png(path, DynamicImage::ImageLuma16(img))
}
