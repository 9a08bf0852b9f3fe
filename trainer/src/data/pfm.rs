//! PFM images (Scene Flow and Middlebury disparities): `PF` (3 channels) or `Pf` (1),
//! a scale whose sign gives the byte order (negative: little endian), rows stored bottom
//! to top.

use std::path::Path;

use autograd::ndarray::{Array3, ArrayD, Axis, IxDyn};

use super::DataError;

/// Reads a PFM as `[channels, H, W]` (channels 1 or 3), top row first.
pub fn read_pfm(path: &Path) -> Result<Array3<f32>, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_pfm(&bytes).map_err(|m| DataError::format(path, m))
}

fn parse_pfm(b: &[u8]) -> Result<Array3<f32>, String> {
    // three whitespace-separated header tokens: kind, "W H", scale; then one whitespace byte
    let mut pos = 0;
    let mut token = || -> Result<String, String> {
        while pos < b.len() && b[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < b.len() && !b[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err("truncated PFM header".into());
        }
        String::from_utf8(b[start..pos].to_vec()).map_err(|_| "PFM header is not text".to_string())
    };
    let kind = token()?;
    let channels = match kind.as_str() {
        "PF" => 3,
        "Pf" => 1,
        other => return Err(format!("not a PFM file (header '{}')", other.chars().take(8).collect::<String>())),
    };
    let w: usize = token()?.parse().map_err(|_| "bad PFM width")?;
    let h: usize = token()?.parse().map_err(|_| "bad PFM height")?;
    let scale: f32 = token()?.parse().map_err(|_| "bad PFM scale")?;
    pos += 1; // the single whitespace byte after the scale
    if w == 0 || h == 0 {
        return Err(format!("PFM size {w}x{h} is empty"));
    }
    // sizes are checked against the bytes present before anything is allocated
    let n = w.checked_mul(h).and_then(|v| v.checked_mul(channels)).ok_or("PFM size overflows")?;
    let end = n.checked_mul(4).and_then(|v| v.checked_add(pos)).ok_or("PFM size overflows")?;
    let data = b.get(pos..end).ok_or_else(|| {
        format!("truncated PFM data: {w}x{h}x{channels} needs {} bytes, {} present", 4 * n, b.len().saturating_sub(pos))
    })?;
    let little = scale < 0.0;
    let mut out = Array3::<f32>::zeros((channels, h, w));
    for (i, c) in data.chunks_exact(4).enumerate() {
        let v = if little {
            f32::from_le_bytes(c.try_into().expect("4"))
        } else {
            f32::from_be_bytes(c.try_into().expect("4"))
        };
        let (row, rest) = (i / (w * channels), i % (w * channels));
        out[[rest % channels, h - 1 - row, rest / channels]] = v;
    }
    Ok(out)
}

/// Writes `[channels, H, W]` (1 or 3 channels) as little-endian PFM.
pub fn write_pfm(path: &Path, img: &ArrayD<f32>) -> Result<(), DataError> {
    let img = match img.ndim() {
        2 => img.clone().insert_axis(Axis(0)),
        3 => img.clone(),
        _ => return Err(DataError::format(path, format!("cannot write a PFM of shape {:?}", img.shape()))),
    };
    let (c, h, w) = (img.shape()[0], img.shape()[1], img.shape()[2]);
    if c != 1 && c != 3 {
        return Err(DataError::format(path, format!("PFM holds 1 or 3 channels, not {c}")));
    }
    let mut out = format!("{}\n{w} {h}\n-1.0\n", if c == 3 { "PF" } else { "Pf" }).into_bytes();
    for row in (0..h).rev() {
        for x in 0..w {
            for ch in 0..c {
                out.extend_from_slice(&img[IxDyn(&[ch, row, x])].to_le_bytes());
            }
        }
    }
    autograd::io::write_atomic(path, &out).map_err(|e| DataError::format(path, e.to_string()))
}
