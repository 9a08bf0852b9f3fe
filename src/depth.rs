//! Depth from disparity for `--focal PX --baseline M`: `Z = f B / d` (metres for a baseline
//! in metres), written as PFM, and a coloured point cloud as binary PLY.
//!
//! The camera is the rectified left one: focal length `f` in pixels of the views as given
//! (before any `--size`), principal point at the image centre, X right, Y down, Z forward
//! (OpenCV's convention).

use std::path::Path;

use autograd::ndarray::{Array2, Array3};

/// The rectified pair's geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Focal length in pixels.
    pub focal: f32,
    /// Distance between the two cameras' centres (metres, or any unit the depth takes).
    pub baseline: f32,
}

impl Camera {
    /// The geometry of `--focal` and `--baseline`: both or neither, both positive.
    pub fn from_flags(focal: Option<f32>, baseline: Option<f32>) -> Result<Option<Camera>, String> {
        match (focal, baseline) {
            (None, None) => Ok(None),
            (Some(_), None) => Err("--focal needs --baseline (the distance between the cameras)".into()),
            (None, Some(_)) => Err("--baseline needs --focal (the focal length in pixels)".into()),
            (Some(f), Some(b)) => {
                if !(f.is_finite() && f > 0.0) {
                    return Err(format!("--focal {f}: the focal length must be a positive number of pixels"));
                }
                if !(b.is_finite() && b > 0.0) {
                    return Err(format!("--baseline {b}: the baseline must be a positive length"));
                }
                Ok(Some(Camera { focal: f, baseline: b }))
            }
        }
    }

    /// Depth `[H, W]` of disparity `d`: `f B / d`, and 0 where there is no disparity
    /// (`d <= 0` or not finite), which no real depth equals.
    pub fn depth(&self, d: &Array2<f32>) -> Array2<f32> {
        d.mapv(|v| if v > 0.0 && v.is_finite() { self.focal * self.baseline / v } else { 0.0 })
    }

    /// The points `(x, y, z)` and colours of every pixel with a depth, row by row.
    pub fn points(&self, depth: &Array2<f32>, colour: &Array3<f32>) -> Vec<([f32; 3], [u8; 3])> {
        let (h, w) = depth.dim();
        let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
        depth
            .indexed_iter()
            .filter(|(_, z)| **z > 0.0)
            .map(|((y, x), &z)| {
                // the ray through the pixel's centre, scaled to depth z
                let p = [(x as f32 + 0.5 - cx) * z / self.focal, (y as f32 + 0.5 - cy) * z / self.focal, z];
                let c = [0, 1, 2].map(|ch| (colour[[ch, y, x]].clamp(0.0, 1.0) * 255.0).round() as u8);
                (p, c)
            })
            .collect()
    }
}

/// Binary little-endian PLY of `points`: float x, y, z and uchar red, green, blue per
/// vertex. Written atomically.
pub fn write_ply(path: &Path, points: &[([f32; 3], [u8; 3])]) -> Result<(), String> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment scve: depth from disparity, left camera, Y down\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        points.len()
    );
    let mut bytes = Vec::with_capacity(header.len() + points.len() * 15);
    bytes.extend_from_slice(header.as_bytes());
    for (p, c) in points {
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(c);
    }
    autograd::io::write_atomic(path, &bytes).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_is_focal_times_baseline_over_disparity() {
        let cam = Camera { focal: 700.0, baseline: 0.5 };
        let d = Array2::from_shape_vec((1, 3), vec![35.0, 0.0, f32::NAN]).unwrap();
        assert_eq!(cam.depth(&d), Array2::from_shape_vec((1, 3), vec![10.0, 0.0, 0.0]).unwrap());
        // a point at the image centre lies on the axis; one to its right has x = z u / f
        let depth = Array2::from_shape_vec((2, 2), vec![0.0, 7.0, 0.0, 14.0]).unwrap();
        let colour = Array3::from_elem((3, 2, 2), 1.0);
        let pts = cam.points(&depth, &colour);
        assert_eq!(pts.len(), 2);
        assert_eq!(pts[0], ([0.5 * 7.0 / 700.0, -0.5 * 7.0 / 700.0, 7.0], [255, 255, 255]));
        assert_eq!(pts[1].0[2], 14.0);
    }

    #[test]
    fn the_flags_come_together_and_positive() {
        assert_eq!(Camera::from_flags(None, None), Ok(None));
        assert!(Camera::from_flags(Some(700.0), None).unwrap_err().contains("--baseline"));
        assert!(Camera::from_flags(None, Some(0.5)).unwrap_err().contains("--focal"));
        assert!(Camera::from_flags(Some(-1.0), Some(0.5)).unwrap_err().contains("--focal -1"));
        assert!(Camera::from_flags(Some(700.0), Some(0.0)).unwrap_err().contains("--baseline 0"));
    }

    #[test]
    fn the_ply_holds_its_header_and_fifteen_bytes_a_point() {
        let p = std::env::temp_dir().join(format!("scve-ply-{}.ply", std::process::id()));
        write_ply(&p, &[([1.0, 2.0, 3.0], [10, 20, 30]), ([4.0, 5.0, 6.0], [40, 50, 60])]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        let end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text[..end].contains("element vertex 2\n"));
        assert_eq!(bytes.len() - end, 30);
        assert_eq!(&bytes[end..end + 4], &1.0f32.to_le_bytes());
        assert_eq!(&bytes[end + 12..end + 15], &[10, 20, 30]);
        std::fs::remove_file(p).unwrap();
    }
}
