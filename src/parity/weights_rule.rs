//! The weights rule of the PCW-Net parity cases (`fnv1a-splitmix-uniform-fanin`, defined in
//! `../shared/parity/README.md`): the networks are too large to ship, so every floating
//! state_dict entry of more than `threshold` elements is left out of the weights file and
//! computed from its key. For key `K`, `s = FNV-1a-64(K)`; element `i` (flat, row-major) is
//! output `i + 1` of SplitMix64 seeded with `s`, mapped to `u` in `[0, 1)` by its top 53
//! bits, and the value is `float32((2u - 1) sqrt(3 / fan_in))` in f64 arithmetic, with
//! `fan_in = numel / shape[0]`.

use std::collections::BTreeMap;

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::store::Slot;
use autograd::{Float, ParamStore, TensorData};

/// The rule's name, as case attributes and file metadata give it.
pub const NAME: &str = "fnv1a-splitmix-uniform-fanin";

/// FNV-1a-64 of `bytes`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// Output `i + 1` of SplitMix64 seeded with `seed`.
fn splitmix(seed: u64, i: u64) -> u64 {
    let mut z = seed.wrapping_add((i + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z ^= z >> 30;
    z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z ^= z >> 27;
    z = z.wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Element `i` of the tensor of key-hash `seed` with fan-in `fan_in`.
pub fn value(seed: u64, i: u64, fan_in: usize) -> f32 {
    let u = (splitmix(seed, i) >> 11) as f64 / (1u64 << 53) as f64;
    let bound = (3.0 / fan_in as f64).sqrt();
    ((2.0 * u - 1.0) * bound) as f32
}

/// The whole tensor of `key` with `shape`.
pub fn tensor(key: &str, shape: &[usize]) -> ArrayD<f32> {
    let seed = fnv1a64(key.as_bytes());
    let numel: usize = shape.iter().product();
    let fan_in = if shape.len() > 1 { numel / shape[0].max(1) } else { numel };
    let data = (0..numel as u64).map(|i| value(seed, i, fan_in.max(1))).collect();
    ArrayD::from_shape_vec(IxDyn(shape), data).expect("numel matches the shape")
}

/// Adds to `tensors` (a weights file's) every entry of `store` the rule defines: floating
/// entries of more than `threshold` elements that the file leaves out. Any other missing
/// entry is an error naming it, as is a file entry the rule would have defined.
pub fn complete<T: Float>(
    tensors: &mut BTreeMap<String, TensorData>,
    store: &ParamStore<T>,
    threshold: usize,
    file: &str,
) -> Result<usize, String> {
    let mut added = 0;
    for (key, slot) in store.entries() {
        let (shape, float) = match slot {
            Slot::Param(v) => (v.shape().to_vec(), true),
            Slot::Buffer(v) => (v.shape().to_vec(), true),
            Slot::IntBuffer(v) => (v.shape().to_vec(), false),
        };
        let ruled = float && shape.iter().product::<usize>() > threshold;
        match (tensors.contains_key(key), ruled) {
            (false, true) => {
                tensors.insert(key.clone(), TensorData::F32(tensor(key, &shape)));
                added += 1;
            }
            (false, false) => {
                return Err(format!("{file}: '{key}' {shape:?} is neither in the file nor defined by the weights rule"))
            }
            (true, true) => {
                return Err(format!(
                    "{file}: '{key}' {shape:?} is in the file, but the weights rule defines every floating entry of \
                     more than {threshold} elements"
                ))
            }
            (true, false) => {}
        }
    }
    Ok(added)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The README's test values.
    #[test]
    fn the_rule_gives_the_published_test_values() {
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        let t = tensor("feature_extraction.firstconv.2.0.weight", &[32, 32, 3, 3]);
        let flat = t.as_slice().unwrap();
        assert_eq!(flat[0], -0.097_698_882_222_175_6_f64 as f32);
        assert_eq!(flat[1], -0.022_606_223_821_640_015_f64 as f32);
        assert_eq!(flat[9215], 0.101_477_459_073_066_71_f64 as f32);
    }
}
